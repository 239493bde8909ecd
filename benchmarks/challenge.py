"""Speed of the closed-loop challenge: one exact trial, one camera trial, the whole Table 2.

Prints, one per line (medians over the trials run; the machine is shared and noisy, so the load
average before and after is printed beside the figures):

    exact_trial_realtime_x: X x      simulated time / wall time of one exact-mode SPA trial (goal >= 50)
    camera_trial_realtime_x: X x     the same in camera mode: render + vision + SPA (goal >= 2)
    table2_parallel_speedup: X x     the 4 methods x 200 layouts exact table through
                                     omnilab.batch.run_batch: wall time of one worker (every trial
                                     in this process, one after another: the straightforward
                                     reference) / wall time of ``--workers`` worker processes
                                     (default 2; pool start-up and warm-up included) (goal >= 1.8)
    table2_4x200_exact_s: X s        the wall time of that table with ``--workers`` workers (goal < 300 s)

Both runs write their rows to a JSON-lines file as a real batch does, and the benchmark checks
that they give the same outcome for every trial. ``--quick`` uses 20 layouts instead of 200 (the
speedup figure is then of the 4 x 20 table); ``--out DIR`` keeps the parallel run's
``trials.jsonl`` in DIR.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from collections import Counter

from omnilab.batch import BatchResult, run_batch
from omnilab.runfile import RunConfig
from omnilab.sim.trial import run_jobs_rows, run_trial, trial_jobs, warm_trial_kernels
from omnilab.table2 import METHODS


def realtime_x(method: str, perception: str, seeds: list[int], params: RunConfig) -> tuple[float, list[str]]:
    ratios, outcomes = [], []
    for seed in seeds:
        t0 = time.perf_counter()
        r = run_trial(params.replace(method=method, perception=perception, planner=None).with_seed(seed))
        wall = time.perf_counter() - t0
        ratios.append(r.metrics.time / wall)
        outcomes.append(f"{seed}:{r.outcome}:{r.metrics.time:.1f}s/{wall:.2f}s")
    return statistics.median(ratios), outcomes


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg()) + f" on {os.cpu_count()} cores"


def table_batch(tasks: list, workers: int, out: str) -> tuple[BatchResult, float, float]:
    """The batch, its wall time (s) and the CPU time (s) it took, this process's and its workers'."""
    c0, t0 = os.times(), time.perf_counter()
    batch = run_batch(tasks, run_jobs_rows, out, workers=workers, initializer=warm_trial_kernels,
                      progress=False)
    c1 = os.times()
    cpu = sum(getattr(c1, k) - getattr(c0, k) for k in ("user", "system", "children_user", "children_system"))
    return batch, time.perf_counter() - t0, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a 4 x 20 table instead of 4 x 200")
    ap.add_argument("--workers", type=int, default=2, help="worker processes of the parallel run")
    ap.add_argument("--out", default=None, help="keep the parallel run's trials.jsonl in this directory")
    args = ap.parse_args()
    params = RunConfig()
    print(f"# start: {load()}")

    run_trial(params.with_seed(0))  # warm up imports and caches
    exact_x, exact_runs = realtime_x("spa", "exact", [1, 2, 3, 4, 5], params)
    camera_x, camera_runs = realtime_x("spa", "camera", [1, 2], params)
    print(f"# exact trials (seed:outcome:sim/wall): {' '.join(exact_runs)}")
    print(f"# camera trials: {' '.join(camera_runs)}")

    n = 20 if args.quick else 200
    tasks = trial_jobs(params, METHODS, list(range(n)))
    with tempfile.TemporaryDirectory() as tmp:
        one, t_one, cpu_one = table_batch(tasks, 1, os.path.join(tmp, "one"))
        print(f"# 4 x {n} exact, 1 worker: {t_one:.1f} s wall, {cpu_one:.1f} s CPU ({load()})")
        par, t_par, cpu_par = table_batch(tasks, args.workers, args.out or os.path.join(tmp, "par"))
        print(f"# 4 x {n} exact, {args.workers} workers: {t_par:.1f} s wall, {cpu_par:.1f} s CPU "
              f"({load()})")
    print(f"# CPU time 1 worker / {args.workers} workers: {cpu_one / cpu_par:.2f} (1 = no work added by the "
          "pool; on a loaded machine the wall-time speedup is capped by this session's share of the cores)")
    def ident(b: BatchResult) -> list[str]:  # as text, so that NaN metrics compare equal
        return [json.dumps([r["key"], r.get("outcome"), r.get("metrics")], sort_keys=True) for r in b.rows]

    same = ident(one) == ident(par)
    print(f"# same outcome and metrics for every trial with 1 and {args.workers} workers: {same}; "
          f"errors: {len(one.errors)} / {len(par.errors)}")
    for m in METHODS:
        c = Counter(r.get("outcome", "error") for r in par.rows if r.get("method") == m)
        print(f"# {m}: {100 * c['success'] / n:.1f} % success, {dict(sorted(c.items()))}")

    print(f"exact_trial_realtime_x: {exact_x:.1f} x")
    print(f"camera_trial_realtime_x: {camera_x:.1f} x")
    print(f"table2_parallel_speedup: {t_one / t_par:.2f} x")
    print(f"table2_4x{n}_exact_s: {t_par:.1f} s")


if __name__ == "__main__":
    main()
