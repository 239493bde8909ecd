"""The four methods of Table 2 on the same 20 random layouts, in the simulator, exact range sensor.

Layouts: ``generate_layout(seed)`` for seeds 0..19 (``--seeds`` to change); every method meets
the same layouts. Trials by :func:`omnilab.sim.trial.run_trial` with the default
:class:`~omnilab.runfile.RunConfig` (0.25 m/s, control 20 Hz, scans at 15 Hz, 60 s, success within
``goal_tolerance`` of the destination without contact or boundary crossing); each method with its
packaged parameters (omnilab/data/methods/<name>.yaml).

Prints ``success_<method>: K/20``, then the mean time and path length of the successful runs.

    .venv/bin/python benchmarks/four_methods_20.py [--seeds 20] [--workers 2]
"""

from __future__ import annotations

import argparse

import numpy as np

from omnilab.batch import run_batch
from omnilab.planning.methods import PAPER_METHODS
from omnilab.runfile import RunConfig
from omnilab.sim.trial import run_jobs_rows, trial_jobs, warm_trial_kernels


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="layouts: seeds 0..N-1")
    ap.add_argument("--workers", type=int, default=2, help="local processes")
    ap.add_argument("--methods", default=",".join(PAPER_METHODS))
    args = ap.parse_args()
    methods = tuple(args.methods.split(","))
    batch = run_batch(trial_jobs(RunConfig(), methods, range(args.seeds)), run_jobs_rows, workers=args.workers,
                      initializer=warm_trial_kernels,
                      progress=False)
    n = args.seeds
    rows = [r for r in batch.rows if r["status"] == "ok"]
    for m in methods:
        fails = ", ".join(f"{r['seed']}:{r['outcome']}" for r in rows if r["method"] == m and r["outcome"] != "success")
        print(f"# {m}: failures {fails or 'none'}")
    for m in methods:
        k = sum(r["method"] == m and r["outcome"] == "success" for r in rows)
        print(f"success_{m}: {k}/{n}")
    for m in methods:
        ok = [r["metrics"] for r in rows if r["method"] == m and r["outcome"] == "success"]
        t = float(np.mean([x["time"] for x in ok])) if ok else float("nan")
        length = float(np.mean([x["path_length"] for x in ok])) if ok else float("nan")
        print(f"mean_time_{m}: {t:.2f} s")
        print(f"mean_path_{m}: {length:.2f} m")
    print(f"wall_time: {batch.wall_time:.1f} s")


if __name__ == "__main__":
    main()
