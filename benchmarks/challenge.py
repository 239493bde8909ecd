"""Speed of the closed-loop challenge: one exact trial, one camera trial, the whole Table 2.

Prints, one per line (medians over the trials run; the machine is shared and noisy, so the load
average before and after is printed beside the figures):

    exact_trial_realtime_x: X x      simulated time / wall time of one exact-mode SPA trial (goal >= 150)
    exact_trial_cpu_realtime_x: X x  the same against its CPU time (less hurt by a loaded machine)
    camera_trial_realtime_x: X x     the same in camera mode: render + vision + SPA (goal >= 20)
    camera_trial_cpu_realtime_x: X x
    table2_parallel_speedup: X x     the 4 methods x 200 layouts exact table through
                                     omnilab.batch.run_batch: wall time of one worker (every trial
                                     in this process, one after another: the straightforward
                                     reference) / wall time of ``--workers`` worker processes
                                     (default 2; pool start-up and warm-up included) (goal >= 1.8)
    table2_4x200_exact_s: X s        the wall time of that table with ``--workers`` workers (goal <= 60 s)
    table2_4x200_exact_cpu_s: X s    the CPU time it took, this process's and its workers'

Both runs write their rows to a JSON-lines file as a real batch does, and the benchmark checks
that they give the same outcome for every trial. ``--quick`` uses 20 layouts instead of 200 (the
speedup figure is then of the 4 x 20 table); ``--out DIR`` keeps the parallel run's
``trials.jsonl`` in DIR; ``--no-serial`` skips the one-worker run (and the speedup figure).

``--against REV`` runs only SPA trials (camera: seeds 1-3, exact: 1-6) of this tree and of git
revision REV, one worker process each, trial by trial in turn (``--rounds`` times over the seeds),
and prints the ratio of their CPU times and whether every trial is the same (outcome, metrics and
every sample).

``--profile`` first prints where a trial's time goes, per stage (CPU time, so that other
processes on a shared machine count less): physics (``World.step``), ray cast (``World.scan``:
the exact sensor and its scan), planner (each method's ``step``), vision (``Vision.process``),
rendering (``OmniCamera.render``) and bookkeeping (everything else: the run loop, the pipeline's
checks, the metrics), over exact trials of each of Table 2's methods and camera trials of SPA;
each stage's time is its own, without the stages it calls.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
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


def realtime_x(method: str, perception: str, seeds: list[int], params: RunConfig) -> tuple[float, float, list[str]]:
    """Median simulated time / wall time and / CPU time of trials, and each trial's figures."""
    ratios, cpu_ratios, outcomes = [], [], []
    for seed in seeds:
        t0, c0 = time.perf_counter(), time.process_time()
        r = run_trial(params.replace(method=method, perception=perception, planner=None).with_seed(seed))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        ratios.append(r.metrics.time / wall)
        cpu_ratios.append(r.metrics.time / cpu)
        outcomes.append(f"{seed}:{r.outcome}:{r.metrics.time:.1f}s/{wall:.2f}s({cpu:.2f}s CPU)")
    return statistics.median(ratios), statistics.median(cpu_ratios), outcomes


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg()) + f" on {os.cpu_count()} cores"


STAGES = (  # (stage, module, class, method): whose own CPU time counts for the stage
    ("physics", "omnilab.sim.world", "World", "step"),
    ("ray cast", "omnilab.sim.world", "World", "scan"),
    ("planner", "omnilab.planning.spa", "SPA", "step"),
    ("planner", "omnilab.planning.spa", "Protected", "step"),
    ("planner", "omnilab.planning.dwa", "DWA", "step"),
    ("planner", "omnilab.planning.apf", "APF", "step"),
    ("vision", "omnilab.vision.stage", "Vision", "process"),
    ("rendering", "omnilab.sim.render", "OmniCamera", "render"),
)


@contextlib.contextmanager
def stage_clock(totals: dict[str, float]):
    """Adds each stage's own CPU time (s) to ``totals`` while the block runs: the methods of
    :data:`STAGES` are wrapped, a call's time less that of the wrapped calls within it."""
    import importlib

    stack: list[float] = []  # the wrapped calls under way: time spent in their children

    def timed(stage, fn):
        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            stack.append(0.0)
            t0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                elapsed = time.process_time() - t0
                children = stack.pop()
                totals[stage] = totals.get(stage, 0.0) + elapsed - children
                if stack:
                    stack[-1] += elapsed
        return wrapper

    saved = []
    for stage, module, cls, name in STAGES:
        owner = getattr(importlib.import_module(module), cls)
        saved.append((owner, name, owner.__dict__[name]))
        setattr(owner, name, timed(stage, owner.__dict__[name]))
    try:
        yield totals
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)


def profile(params: RunConfig) -> None:
    """Prints each stage's share of exact trials (Table 2's methods) and camera trials (SPA)."""
    for perception, methods, seeds in (("exact", METHODS, [1, 2, 3, 4]), ("camera", ("spa",), [1])):
        totals: dict[str, float] = {}
        sim = 0.0
        c0 = time.process_time()
        with stage_clock(totals):
            for m in methods:
                for seed in seeds:
                    r = run_trial(params.replace(method=m, perception=perception, planner=None).with_seed(seed))
                    sim += r.metrics.time
        cpu = time.process_time() - c0
        totals["bookkeeping"] = cpu - sum(totals.values())
        print(f"# profile, {perception} ({', '.join(methods)}; seeds {seeds}): {sim:.1f} s simulated in "
              f"{cpu:.2f} s CPU ({sim / cpu:.0f} x real time in CPU time; {load()})")
        for stage in ("physics", "ray cast", "planner", "vision", "rendering", "bookkeeping"):
            t = totals.get(stage, 0.0)
            print(f"#   {stage:12s} {t:7.3f} s CPU  {100 * t / cpu:5.1f} %  {1e3 * t / (sim * 20):.3f} ms a control tick")


def serve_trials(perception: str) -> None:
    """Worker: warms up, then for each seed read from stdin (one a line) runs that SPA trial of this
    process's omnilab and writes a JSON line: its CPU time (s), simulated time (s) and a digest of
    its outcome, metrics and every sample (pose, velocity, command)."""
    import hashlib
    import sys

    import numpy as np

    params = RunConfig()
    run_trial(params.replace(perception=perception).with_seed(0).updated(time_limit=1.0))  # warm up
    print("ready", flush=True)
    for line in sys.stdin:
        seed = int(line)
        c0 = time.process_time()
        r = run_trial(params.replace(method="spa", perception=perception, planner=None).with_seed(seed))
        cpu = time.process_time() - c0
        digest = hashlib.sha256(repr((r.outcome, r.metrics)).encode())
        for a in (r.times, r.poses, r.v_world, r.commands):
            digest.update(np.ascontiguousarray(a).tobytes())
        print(json.dumps({"seed": seed, "cpu": cpu, "sim": r.metrics.time, "digest": digest.hexdigest()}),
              flush=True)


def against(rev: str, perception: str, seeds: list[int], rounds: int) -> None:
    """This tree's trials against git revision ``rev``'s (:func:`revision.tree_of`), one worker
    process each, trial by trial in turn (the order swapped every trial), ``rounds`` times over
    ``seeds``: the ratio of their CPU times per trial, and whether every trial is the same."""
    import subprocess
    import sys

    from revision import HERE, tree_of

    workers = {}
    for name, root in (("old", tree_of(rev)), ("new", HERE)):
        workers[name] = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker", perception],
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=root,
                                         env=dict(os.environ, PYTHONPATH=root))
    for w in workers.values():
        assert w.stdout.readline().strip() == "ready"
    rows: dict[str, list[dict]] = {"old": [], "new": []}
    try:
        k = 0
        for _ in range(rounds):
            for seed in seeds:
                for name in (("old", "new") if k % 2 == 0 else ("new", "old")):
                    workers[name].stdin.write(f"{seed}\n")
                    workers[name].stdin.flush()
                    rows[name].append(json.loads(workers[name].stdout.readline()))
                k += 1
    finally:
        for w in workers.values():
            w.stdin.close()
            w.wait()
    old_rows, new_rows = rows["old"], rows["new"]
    same = [o["digest"] for o in old_rows] == [n["digest"] for n in new_rows]
    ratios = [o["cpu"] / n["cpu"] for o, n in zip(old_rows, new_rows)]
    old_x = statistics.median(o["sim"] / o["cpu"] for o in old_rows)
    new_x = statistics.median(n["sim"] / n["cpu"] for n in new_rows)
    print(f"# {perception} trials, seeds {seeds}, {rounds} rounds, against {rev}: every trial the same (outcome, "
          f"metrics, every sample): {same}; {load()}")
    print(f"{perception}_trial_cpu_realtime_x_{rev}: {old_x:.1f} x")
    print(f"{perception}_trial_cpu_realtime_x_this: {new_x:.1f} x")
    print(f"{perception}_trial_speedup_vs_{rev}: {statistics.median(ratios):.2f} x (median of the per-trial CPU "
          f"time ratios; {min(ratios):.2f}-{max(ratios):.2f})")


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
    ap.add_argument("--profile", action="store_true", help="print where a trial's time goes, per stage")
    ap.add_argument("--no-serial", action="store_true", help="skip the one-worker run of the table")
    ap.add_argument("--against", metavar="REV", help="only: camera and exact SPA trials of this tree against "
                    "git revision REV's, in worker processes taking turns (CPU time ratios, same trials)")
    ap.add_argument("--rounds", type=int, default=4, help="--against: rounds of the two taking turns")
    ap.add_argument("--worker", help=argparse.SUPPRESS)  # perception: serve_trials
    args = ap.parse_args()
    if args.worker:
        serve_trials(args.worker)
        return
    if args.against:
        print(f"# start: {load()}")
        against(args.against, "camera", [1, 2, 3], args.rounds)
        against(args.against, "exact", [1, 2, 3, 4, 5, 6], args.rounds)
        print(f"# end: {load()}")
        return
    params = RunConfig()
    print(f"# start: {load()}")

    run_trial(params.with_seed(0))  # warm up imports and caches
    if args.profile:
        for m in METHODS:
            run_trial(params.replace(method=m, planner=None).with_seed(0))
        run_trial(params.replace(perception="camera").with_seed(0).updated(time_limit=1.0))
        profile(params)
    # medians over more trials than the figure needs: a shared machine's speed drifts for seconds
    exact_x, exact_cpu_x, exact_runs = realtime_x("spa", "exact", list(range(1, 11)), params)
    camera_x, camera_cpu_x, camera_runs = realtime_x("spa", "camera", list(range(1, 7)), params)
    print(f"# exact trials (seed:outcome:sim/wall): {' '.join(exact_runs)}")
    print(f"# camera trials: {' '.join(camera_runs)}")

    n = 20 if args.quick else 200
    tasks = trial_jobs(params, METHODS, list(range(n)))
    with tempfile.TemporaryDirectory() as tmp:
        one = None
        if not args.no_serial:
            one, t_one, cpu_one = table_batch(tasks, 1, os.path.join(tmp, "one"))
            print(f"# 4 x {n} exact, 1 worker: {t_one:.1f} s wall, {cpu_one:.1f} s CPU ({load()})")
        par, t_par, cpu_par = table_batch(tasks, args.workers, args.out or os.path.join(tmp, "par"))
        print(f"# 4 x {n} exact, {args.workers} workers: {t_par:.1f} s wall, {cpu_par:.1f} s CPU "
              f"({load()})")

    def ident(b: BatchResult) -> list[str]:  # as text, so that NaN metrics compare equal
        return [json.dumps([r["key"], r.get("outcome"), r.get("metrics")], sort_keys=True) for r in b.rows]

    if one is not None:
        print(f"# CPU time 1 worker / {args.workers} workers: {cpu_one / cpu_par:.2f} (1 = no work added by the "
              "pool; on a loaded machine the wall-time speedup is capped by this session's share of the cores)")
        print(f"# same outcome and metrics for every trial with 1 and {args.workers} workers: "
              f"{ident(one) == ident(par)}; errors: {len(one.errors)} / {len(par.errors)}")
    for m in METHODS:
        c = Counter(r.get("outcome", "error") for r in par.rows if r.get("method") == m)
        print(f"# {m}: {100 * c['success'] / n:.1f} % success, {dict(sorted(c.items()))}")

    print(f"# end: {load()}")
    print(f"exact_trial_realtime_x: {exact_x:.1f} x")
    print(f"exact_trial_cpu_realtime_x: {exact_cpu_x:.1f} x")
    print(f"camera_trial_realtime_x: {camera_x:.1f} x")
    print(f"camera_trial_cpu_realtime_x: {camera_cpu_x:.1f} x")
    if one is not None:
        print(f"table2_parallel_speedup: {t_one / t_par:.2f} x")
    print(f"table2_4x{n}_exact_s: {t_par:.1f} s")
    print(f"table2_4x{n}_exact_cpu_s: {cpu_par:.1f} s")


if __name__ == "__main__":
    main()
