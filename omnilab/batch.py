"""Batches of jobs in local processes (interim form; the batch runner replaces it).

``run_batch(jobs, run_chunk, workers=...)`` runs ``run_chunk`` on chunks of ``jobs`` and returns
one row per job, in job order.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True, eq=False)
class BatchResult:
    rows: tuple[dict[str, Any], ...]  # one per finished job, in job order
    interrupted: bool = False
    wall_time: float = 0.0  # s
    requested: int = 0  # jobs asked for


def run_batch(jobs: Sequence[Any], run_chunk: Callable[[list[Any]], list[dict[str, Any]]],
              out: str | Path | None = None, *, workers: int | None = None,
              scheduler_address: str | None = None, resume: bool = False, overwrite: bool = False,
              chunk_size: int | None = None, progress: bool | None = None, desc: str = "trials") -> BatchResult:
    jobs = list(jobs)
    t0 = _time.perf_counter()
    chunk = chunk_size or 4
    chunks = [jobs[i:i + chunk] for i in range(0, len(jobs), chunk)]
    if workers == 1 or len(chunks) <= 1:
        rows = [r for c in chunks for r in run_chunk(c)]
    else:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            rows = [r for part in ex.map(run_chunk, chunks) for r in part]
    return BatchResult(tuple(rows), False, _time.perf_counter() - t0, len(jobs))
