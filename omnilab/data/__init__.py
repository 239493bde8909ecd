"""The data that ships with omnilab: the default calibration and the methods' parameter files.

Read through :func:`path`, which finds them with :mod:`importlib.resources`, so a regular
(non-editable) install has them too::

    omnilab/data/calibration_default.json   the team's camera and mirror, datasheet values
    omnilab/data/methods/<method>.yaml      each method's default parameters
    omnilab/data/recordings/*.mcap          sample recorded runs (notebook 07)
"""

from __future__ import annotations

import functools
from importlib.resources import files
from pathlib import Path


@functools.cache
def _root() -> Path:
    """This package's directory, found once (:func:`importlib.resources.files` takes ~1 ms)."""
    return Path(str(files("omnilab.data")))


def path(*parts: str) -> Path:
    """The file ``omnilab/data/<parts...>`` of the installed package (it must exist)."""
    p = _root().joinpath(*parts)
    if not p.exists():
        raise FileNotFoundError(f"omnilab ships no data file {'/'.join(parts)} (looked in {p.parent})")
    return p
