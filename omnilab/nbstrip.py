"""Notebooks in ``notebooks/`` are stored without outputs, in one canonical form.

The mechanism (README "The notebooks"): JupyterLab started by ``make lab`` runs
:func:`pre_save_hook` on every save (``--ContentsManager.pre_save_hook=omnilab.nbstrip.pre_save_hook``),
so whatever Lab writes into ``notebooks/`` (autosave included) has no outputs, no execution
counts, no widget state and the same metadata as the committed file: working in Lab leaves
``git status`` clean unless cells were edited. The outputs stay visible in the browser; they are
never written. For a notebook saved some other way (plain ``jupyter lab``, VS Code), ``make strip``
(``python -m omnilab.nbstrip notebooks/*.ipynb``) rewrites it canonically, and
``python -m omnilab.nbstrip --check FILE...`` lists the files that are not.

Which directories are stripped: the ``notebooks/`` directory next to this package (an editable
install, as ``make`` sets up) and every directory in ``OMNILAB_STRIP_DIRS`` (``os.pathsep``
separated; the browser test strips its temporary copy this way). Notebooks elsewhere are saved
as Lab gives them.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

STRIP_DIRS_VAR = "OMNILAB_STRIP_DIRS"
KERNELSPEC = (("display_name", "Python 3"), ("language", "python"), ("name", "python3"))
CELL_METADATA_KEPT = ("tags",)  # every other cell metadata key (collapsed, scrolled, execution) goes


def strip_notebook(nb: Any) -> Any:
    """``nb`` (an ``nbformat.NotebookNode`` or the same as plain dicts) in canonical stored form,
    changed in place and returned: no outputs, no execution counts, cell metadata only ``tags``,
    notebook metadata only the kernelspec, ``language_info: {name: python}`` and keys other than
    ``widgets``."""
    for cell in nb["cells"]:
        if cell.get("cell_type") == "code":
            cell["outputs"] = []
            cell["execution_count"] = None
        meta = cell.get("metadata", {})
        cell["metadata"] = type(meta)({k: meta[k] for k in CELL_METADATA_KEPT if k in meta})
    meta = nb.setdefault("metadata", {})
    meta.pop("widgets", None)
    meta["kernelspec"] = type(meta)(dict(KERNELSPEC))
    meta["language_info"] = type(meta)({"name": "python"})
    return nb


def canonical_text(text: str) -> str:
    """The canonical file contents of the notebook JSON ``text`` (as the Jupyter server writes a
    notebook: ``nbformat.writes`` and a final newline)."""
    import nbformat

    nb = nbformat.reads(text, as_version=nbformat.NO_CONVERT)
    out = nbformat.writes(strip_notebook(nb))
    return out if out.endswith("\n") else out + "\n"


def strip_dirs() -> list[Path]:
    """The directories whose notebooks are stripped on save (see the module docstring)."""
    dirs = [Path(__file__).resolve().parent.parent / "notebooks"]
    extra = os.environ.get(STRIP_DIRS_VAR, "")
    dirs += [Path(d).resolve() for d in extra.split(os.pathsep) if d]
    return dirs


def is_stripped_here(os_path: str | Path) -> bool:
    p = Path(os_path).resolve()
    return p.suffix == ".ipynb" and any(p.parent == d or d in p.parents for d in strip_dirs())


def pre_save_hook(model: dict, path: str, contents_manager: Any, **kwargs: Any) -> None:
    """Jupyter server ``ContentsManager.pre_save_hook``: strip a notebook saved into one of
    :func:`strip_dirs`, in place in the save ``model``."""
    if model.get("type") != "notebook" or not isinstance(model.get("content"), dict):
        return
    os_path = contents_manager._get_os_path(path) if hasattr(contents_manager, "_get_os_path") else path
    if is_stripped_here(os_path):
        strip_notebook(model["content"])


def strip_file(path: str | Path, check: bool = False) -> bool:
    """True when ``path`` was not canonical (and, unless ``check``, rewrite it so)."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    canon = canonical_text(text)
    if canon == text:
        return False
    if not check:
        path.write_text(canon, encoding="utf-8")
    return True


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m omnilab.nbstrip",
                                     description="Strip notebooks' outputs into the stored form.")
    parser.add_argument("paths", nargs="+", type=Path, metavar="NOTEBOOK")
    parser.add_argument("--check", action="store_true", help="only list the files that are not stripped; exit 1 if any")
    args = parser.parse_args(argv)
    changed = [p for p in args.paths if strip_file(p, check=args.check)]
    for p in changed:
        print(f"{'not stripped' if args.check else 'stripped'}: {p}")
    return 1 if (args.check and changed) else 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
