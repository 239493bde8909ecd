"""Every notebook at full length, headless (``OMNILAB_TESTING`` unset, ``OMNILAB_HEADLESS=1``):
the loops, poses and trials a student's run takes, so that no failure hides behind a shortened
loop (notebook 02 once stopped at frame 15 of 40 on a pose inside an obstacle).

Not part of the plain ``pytest`` run; ``.ci/run`` runs it with ``python -m pytest tests/full``
(about 4-5 minutes for notebooks 01-06 on 2 cores, most of it notebook 06's Table 2).
"""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_notebooks import NOTEBOOKS, run_headless  # noqa: E402

FULL_LIMIT_S = 1500  # s, one notebook at full length (06: 2-3 min here)


@pytest.mark.notebook
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_full_length(path: Path) -> None:
    run_headless(path, short=False, limit=FULL_LIMIT_S)
