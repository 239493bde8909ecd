"""The switch that notebooks and long loops read to run short under test.

``OMNILAB_TESTING=1`` (set by the notebook tests) makes :func:`is_testing` true; notebooks
write ``range(100 if not is_testing() else 2)``.
"""

from __future__ import annotations

import os

ENV_VAR = "OMNILAB_TESTING"


def is_testing() -> bool:
    return os.environ.get(ENV_VAR, "") not in ("", "0")


def shorten(full: int, testing: int) -> int:
    """``full`` normally, ``testing`` under test."""
    return testing if is_testing() else full


def interact(f, **widgets):
    """``ipywidgets.interact(f, **widgets)`` in a live notebook; under test, one call of ``f``
    with its defaults (nbclient can wait forever on widget output: nbclient issue #312)."""
    if is_testing():
        return f()
    from ipywidgets import interact as widget_interact

    return widget_interact(f, **widgets)
