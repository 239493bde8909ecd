"""The four methods of Table 2 on the same 20 random layouts, in the simulator, exact range sensor.

Layouts: ``generate_layout(seed)`` for seeds 0..19 (``--seeds`` to change); every method meets
the same layouts. Trials by :func:`omnilab.sim.challenge.run_trial` with its default
:class:`TrialParams` (0.25 m/s, control 20 Hz, scans at 15 Hz, 60 s, success within
``goal_tolerance`` of the destination without contact or boundary crossing); each method with its
parameters from data/methods/<name>.yaml.

Prints ``success_<method>: K/20``, then the mean time and path length of the successful runs.

    .venv/bin/python benchmarks/four_methods_20.py [--seeds 20] [--workers 2]
"""

from __future__ import annotations

import argparse

import numpy as np

from omnilab.planning.methods import METHOD_NAMES
from omnilab.sim.challenge import run_jobs, trial_jobs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="layouts: seeds 0..N-1")
    ap.add_argument("--workers", type=int, default=2, help="local processes")
    ap.add_argument("--methods", default=",".join(METHOD_NAMES))
    args = ap.parse_args()
    methods = tuple(args.methods.split(","))
    batch = run_jobs(trial_jobs(methods, range(args.seeds), "exact"), workers=args.workers, progress=False)
    n = args.seeds
    for m in methods:
        res = [r for r in batch.results if r.method == m]
        fails = ", ".join(f"{r.seed}:{r.outcome}" for r in res if not r.success)
        print(f"# {m}: failures {fails or 'none'}")
    for m in methods:
        res = [r for r in batch.results if r.method == m]
        k = sum(r.success for r in res)
        print(f"success_{m}: {k}/{n}")
    for m in methods:
        ok = [r for r in batch.results if r.method == m and r.success]
        t = float(np.mean([r.metrics.time for r in ok])) if ok else float("nan")
        length = float(np.mean([r.metrics.path_length for r in ok])) if ok else float("nan")
        print(f"mean_time_{m}: {t:.2f} s")
        print(f"mean_path_{m}: {length:.2f} m")
    print(f"wall_time: {batch.wall_time:.1f} s")


if __name__ == "__main__":
    main()
