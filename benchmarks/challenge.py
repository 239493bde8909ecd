"""Speed of the closed-loop challenge: one exact trial, one camera trial, the whole Table 2.

Prints, one per line (medians over the trials run; the machine is shared and noisy):

    exact_trial_realtime_x: X x      simulated time / wall time of one exact-mode SPA trial (goal >= 50)
    camera_trial_realtime_x: X x     the same in camera mode: render + vision + SPA (goal >= 2)
    table2_parallel_speedup: X x     a small table on all cores vs the same jobs one by one in
                                     this process (the straightforward reference)
    table2_4x200_exact_s: X s        the whole 4 methods x 200 layouts exact table (goal < 300 s)

``--quick`` skips the 4 x 200 table; ``--out DIR`` also writes that table (as ``omnilab table2``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from omnilab.batch import run_batch
from omnilab.runfile import RunConfig
from omnilab.sim.trial import run_jobs_rows, run_trial, trial_jobs
from omnilab.table2 import METHODS, table2, write_table2


def realtime_x(method: str, perception: str, seeds: list[int], params: RunConfig) -> tuple[float, list[str]]:
    ratios, outcomes = [], []
    for seed in seeds:
        t0 = time.perf_counter()
        r = run_trial(params.replace(method=method, perception=perception, planner=None).with_seed(seed))
        wall = time.perf_counter() - t0
        ratios.append(r.metrics.time / wall)
        outcomes.append(f"{seed}:{r.outcome}:{r.metrics.time:.1f}s/{wall:.2f}s")
    return statistics.median(ratios), outcomes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="skip the 4 x 200 exact table")
    ap.add_argument("--workers", type=int, default=os.cpu_count(), help="processes for the tables")
    ap.add_argument("--out", default=None, help="also write the 4 x 200 table (CSV, markdown, PNGs) here")
    args = ap.parse_args()
    params = RunConfig()

    run_trial(params.with_seed(0))  # warm up imports and caches
    exact_x, exact_runs = realtime_x("spa", "exact", [1, 2, 3, 4, 5], params)
    camera_x, camera_runs = realtime_x("spa", "camera", [1, 2], params)
    print(f"# exact trials (seed:outcome:sim/wall): {' '.join(exact_runs)}")
    print(f"# camera trials: {' '.join(camera_runs)}")

    jobs = trial_jobs(params, METHODS, list(range(100, 106)))
    t0 = time.perf_counter()
    run_batch(jobs, run_jobs_rows, workers=1, progress=False)
    t_ref = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_batch(jobs, run_jobs_rows, workers=args.workers, progress=False)
    t_par = time.perf_counter() - t0
    print(f"# {len(jobs)} jobs: one process {t_ref:.1f} s, {args.workers} workers {t_par:.1f} s")

    print(f"exact_trial_realtime_x: {exact_x:.1f} x")
    print(f"camera_trial_realtime_x: {camera_x:.1f} x")
    print(f"table2_parallel_speedup: {t_ref / t_par:.2f} x")
    if not args.quick:
        t0 = time.perf_counter()
        table = table2(params, METHODS, seeds=range(200), workers=args.workers, progress=False)
        wall = time.perf_counter() - t0
        rates = ", ".join(f"{r.method} {100 * r.success_rate:.1f} %" for r in table.rows)
        print(f"# 4 x 200 exact: {rates}")
        if args.out:
            write_table2(table, args.out)
            print(table.to_markdown())
        print(f"table2_4x200_exact_s: {wall:.1f} s")


if __name__ == "__main__":
    main()
