"""Do Table 2 and the speed curve give the same outcome for every trial as a reference run?

A speed-up of the simulator or of a planner must not change what a trial does. This runs the
4 methods x N exact Table 2 (Table 2's limits) and the speed curve (the 4 methods at 0.25, 0.5,
0.75, 1 and 1.25 m/s with ``limits.max_accel`` 2.5 m/s^2, as docs/results.md's curve), seeds 0 to
N-1 (default 200; ``--first F`` starts them at F), and writes each trial's outcome and metrics, one JSON object per trial key, to
``--write FILE``; with ``--against FILE`` (a file the same script wrote with an earlier version of
the code, e.g. main's) it compares trial by trial and lists every trial whose outcome differs.
``--only table2`` or ``--only curve`` runs one of the two; ``--perception camera`` runs them with
the camera (rendering + vision) instead of the exact ray cast (slower: use fewer trials).

Prints, one per line:

    trials: N                       trials run
    outcome_differences: K          trials whose outcome differs from the reference (goal 0)
    metric_differences: K           trials whose metrics differ in any digit (0 = bit for bit)
    wall_time: T s                  the batch's wall time

    PYTHONPATH=$PWD .venv/bin/python benchmarks/same_outcomes.py --write /tmp/main.json
    PYTHONPATH=$PWD .venv/bin/python benchmarks/same_outcomes.py --against /tmp/main.json
"""

from __future__ import annotations

import argparse
import json
import os
import time

from omnilab.batch import run_batch
from omnilab.runfile import RunConfig
from omnilab.sim.trial import run_jobs_rows, trial_jobs, warm_trial_kernels
from omnilab.table2 import METHODS

CURVE_SPEEDS = (0.25, 0.5, 0.75, 1.0, 1.25)  # m/s, docs/results.md's speed curve
CURVE_ACCEL = 2.5  # m/s^2, the base of the speed curve


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg()) + f" on {os.cpu_count()} cores"


def jobs(n: int, only: str | None, first: int = 0, perception: str = "exact") -> list:
    seeds = list(range(first, first + n))
    cfg = RunConfig() if perception == "exact" else RunConfig().updated(perception=perception)
    out = []
    if only in (None, "table2"):
        out += trial_jobs(cfg, METHODS, seeds, tag="table2")
    if only in (None, "curve"):
        base = cfg.updated(("limits.max_accel", CURVE_ACCEL))
        for v in CURVE_SPEEDS:
            out += trial_jobs(base.updated(speed=v), METHODS, seeds, tag=f"curve_{v:g}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200, help="layouts (seeds FIRST..FIRST+N-1)")
    ap.add_argument("--first", type=int, default=0, help="the first seed")
    ap.add_argument("--perception", choices=("exact", "camera"), default="exact")
    ap.add_argument("--only", choices=("table2", "curve"), default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--write", default=None, help="write every trial's outcome and metrics here")
    ap.add_argument("--against", default=None, help="compare with a file --write wrote")
    args = ap.parse_args()
    print(f"# start: {load()}")
    t0 = time.perf_counter()
    batch = run_batch(jobs(args.trials, args.only, args.first, args.perception), run_jobs_rows, workers=args.workers,
                      initializer=warm_trial_kernels, progress=False)
    wall = time.perf_counter() - t0
    errors = [r for r in batch.rows if r["status"] != "ok"]
    for r in errors:
        print(f"# error: {r['key']}: {r['error']}")
    # as text, so that NaN metrics compare equal
    got = {r["key"]: [r.get("outcome"), json.dumps(r.get("metrics"), sort_keys=True)] for r in batch.rows}
    if args.write:
        with open(args.write, "w") as f:
            json.dump(got, f, sort_keys=True)
    n_out = n_met = 0
    if args.against:
        with open(args.against) as f:
            ref = json.load(f)
        missing = sorted(set(got) - set(ref))
        if missing:
            print(f"# {len(missing)} trials not in the reference, e.g. {missing[:3]}")
        for key in sorted(set(got) & set(ref)):
            if got[key][0] != ref[key][0]:
                n_out += 1
                print(f"# outcome differs: {key}: {ref[key][0]} -> {got[key][0]}")
            elif got[key][1] != ref[key][1]:
                n_met += 1
        print(f"# compared {len(set(got) & set(ref))} trials with {args.against}")
    print(f"# end: {load()}")
    print(f"trials: {len(got)}")
    if args.against:
        print(f"outcome_differences: {n_out}")
        print(f"metric_differences: {n_met}")
    print(f"errors: {len(errors)}")
    print(f"wall_time: {wall:.1f} s")


if __name__ == "__main__":
    main()
