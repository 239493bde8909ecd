"""The two switches that notebooks and long loops read: short runs, and no browser attached.

- ``OMNILAB_TESTING=1`` makes :func:`is_testing` true: long loops run short
  (``range(shorten(100, 2))``). Nothing else changes.
- ``OMNILAB_HEADLESS=1`` says no browser shows the notebook (nbclient in the tests, a batch
  run): :func:`interact` calls its function once with its defaults instead of building sliders
  (nbclient can wait forever on widget output: nbclient issue #312), and the Rerun viewer
  writes ``out/NN_name.rrd`` instead of showing itself inline. ``OMNILAB_HEADLESS=0`` forces a
  live notebook (the browser test runs short *and* live). Unset, headless follows
  ``OMNILAB_TESTING`` (and ``OMNILAB_NO_VIEWER=1``), as before these were two switches.

The test runs: headless, short (``tests/test_notebooks.py``); headless, full length
(``tests/full/``); live in Chromium, short (``tests/browser/``).
"""

from __future__ import annotations

import os

ENV_VAR = "OMNILAB_TESTING"
HEADLESS_VAR = "OMNILAB_HEADLESS"


def _flag(name: str) -> bool | None:
    value = os.environ.get(name)
    if value is None or value == "":
        return None
    return value not in ("0", "false", "no")


def is_testing() -> bool:
    """Long loops run short (``OMNILAB_TESTING=1``)."""
    return bool(_flag(ENV_VAR))


def is_headless() -> bool:
    """No browser shows this notebook: no widgets, no inline viewer (see the module docstring)."""
    flag = _flag(HEADLESS_VAR)
    if flag is not None:
        return flag
    return is_testing() or bool(_flag("OMNILAB_NO_VIEWER"))


def shorten(full, testing):
    """``full`` normally, ``testing`` under test (``OMNILAB_TESTING=1``)."""
    return testing if is_testing() else full


def interact(f, **widgets):
    """``ipywidgets.interact(f, **widgets)`` with a browser attached; headless, one call of
    ``f`` with its defaults.

    Live, every slider shows its whole name (``description_width: initial``, 480 px wide) and
    redraws when released rather than at every pixel of a drag (``continuous_update=False``:
    the callbacks draw figures). Returns None: the widget is displayed here, and a cell that
    ends with ``interact(...)`` must not display it a second time as its result.
    """
    if is_headless():
        f()
        return None
    from IPython.display import display
    from ipywidgets import Layout, interactive

    built = interactive(f, **widgets)
    for control in built.children[:-1]:
        if hasattr(control, "continuous_update"):
            control.continuous_update = False
        if hasattr(control.style, "description_width"):
            control.style.description_width = "initial"
        control.layout = Layout(width="480px")
    display(built)
    return None


def execute_notebook(path, timeout: float = 1800.0) -> list[str]:
    """Run the notebook at ``path`` in a fresh ``python3`` kernel (working directory: its
    folder) with nbclient, as the tests do; returns its error outputs as ``"cell N: Name: value"``
    (empty: it ran clean). The switches come from the environment (set them before calling)."""
    from pathlib import Path

    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError

    path = Path(path)
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=timeout, startup_timeout=120, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    try:
        client.execute()
    except CellExecutionError:
        pass  # the error output is in the cell; reported below
    return [f"cell {i}: {o.ename}: {o.evalue}" for i, c in enumerate(nb.cells) if c.cell_type == "code"
            for o in c.outputs if o.output_type == "error"]


def main(argv=None) -> int:
    """``python -m omnilab.testing NOTEBOOK [--timeout S]``: run one notebook headless, print its
    errors, exit 1 if any."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m omnilab.testing", description=main.__doc__)
    parser.add_argument("notebook")
    parser.add_argument("--timeout", type=float, default=1800.0, metavar="S", help="per cell (default %(default)s)")
    args = parser.parse_args(argv)
    errors = execute_notebook(args.notebook, args.timeout)
    for e in errors:
        print(e, file=sys.stderr)
    return 1 if errors else 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
