"""A git revision's ``omnilab/`` package, for benchmarks that time this tree against it
(``--against REV``): extracted once into a directory of the temporary folder (numba's cache is
kept there with it), so a worker process run with ``PYTHONPATH`` set to it imports that revision."""

from __future__ import annotations

import os
import subprocess
import tempfile

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # this tree's root


def tree_of(rev: str) -> str:
    """The directory holding revision ``rev``'s ``omnilab/`` (extracted on the first call)."""
    sha = subprocess.run(["git", "rev-parse", rev], capture_output=True, text=True, check=True, cwd=HERE).stdout.strip()
    root = os.path.join(tempfile.gettempdir(), f"omnilab_rev_{sha[:12]}")
    if not os.path.isdir(os.path.join(root, "omnilab")):
        os.makedirs(root, exist_ok=True)
        tar = subprocess.run(["git", "archive", sha, "omnilab"], capture_output=True, check=True, cwd=HERE).stdout
        subprocess.run(["tar", "-x", "-C", root], input=tar, check=True)
    return root
