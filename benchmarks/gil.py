"""How late a real-time thread wakes while the control thread renders and runs vision.

The base driver's sender is such a thread (SCHED_FIFO where allowed, 50 Hz): it needs the
interpreter lock for every frame it sends, so a compiled kernel that keeps the lock while it runs
delays it by up to the kernel's length. This benchmark runs, in one process, a thread that asks
to wake every 2 ms (SCHED_FIFO priority 10 where allowed, the switch interval at ``robot run``'s
0.5 ms) while the main thread renders camera frames of layout 3 from random poses and passes each
through the vision stage, and prints the thread's wake-up lateness (p99, p99.9, max).

``--against REV`` runs the same in a process importing revision REV's package
(``benchmarks/revision.py``), the two taking turns for ``--rounds`` rounds, and prints the median
of each and their ratio. Run: ``python benchmarks/gil.py [--seconds S] [--rounds N] [--against REV]``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def measure(seconds: float) -> dict[str, float]:
    from omnilab.geometry import Pose2
    from omnilab.runfile import RunConfig
    from omnilab.sim.field import generate_layout
    from omnilab.sim.render import OmniCamera
    from omnilab.vision.stage import Vision, VisionParams

    cal = RunConfig(perception="camera").calibration
    cam, vision = OmniCamera(cal, generate_layout(3)), Vision(cal, VisionParams())
    rng = np.random.default_rng(0)
    poses = []
    while len(poses) < 40:  # poses off the boxes, each rendered and seen once (the kernels compiled)
        pose = Pose2(rng.uniform(-2.0, 2.0), rng.uniform(-1.2, 1.2), rng.uniform(-np.pi, np.pi))
        try:
            vision.process(cam.render(pose).image)
        except ValueError:  # a pose inside a box
            continue
        poses.append(pose)
    late: list[float] = []
    stop = threading.Event()
    fifo = "SCHED_FIFO priority 10"

    def waker() -> None:
        nonlocal fifo
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        except (OSError, AttributeError) as exc:
            fifo = f"normal ({exc})"
        due = time.perf_counter()
        while not stop.is_set():
            due += 0.002
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            late.append(time.perf_counter() - due)

    before = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    thread = threading.Thread(target=waker)
    thread.start()
    n, end = 0, time.perf_counter() + seconds
    try:
        while time.perf_counter() < end:
            vision.process(cam.render(poses[n % len(poses)]).image)
            n += 1
    finally:
        stop.set()
        thread.join()
        sys.setswitchinterval(before)
    ms = np.asarray(late) * 1e3
    return {"p99": float(np.percentile(ms, 99)), "p999": float(np.percentile(ms, 99.9)), "max": float(ms.max()),
            "frames_per_s": n / seconds, "thread": fifo}


def run_in(tree: str, seconds: float) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=tree)
    out = subprocess.run([sys.executable, __file__, "--child", str(seconds)], env=env, capture_output=True,
                         text=True, check=True, cwd=tree).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv: list[str]) -> None:
    if "--child" in argv:
        print(json.dumps(measure(float(argv[argv.index("--child") + 1]))))
        return
    seconds = float(argv[argv.index("--seconds") + 1]) if "--seconds" in argv else 5.0
    rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else 3
    rev = argv[argv.index("--against") + 1] if "--against" in argv else None
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores shared with other jobs)")
    trees = {"this": os.path.dirname(HERE)}
    if rev is not None:
        sys.path.insert(0, HERE)
        from revision import tree_of

        trees[rev] = tree_of(rev)
    res: dict[str, list[dict[str, float]]] = {k: [] for k in trees}
    for r in range(rounds):
        for name, tree in trees.items():
            m = run_in(tree, seconds)
            res[name].append(m)
            print(f"round {r + 1} {name}: p99 {m['p99']:.3f} ms, p99.9 {m['p999']:.3f} ms, max {m['max']:.3f} ms, "
                  f"{m['frames_per_s']:.0f} frames/s ({m['thread']})", flush=True)
    print(f"load_average_1min: {os.getloadavg()[0]:.2f} (on 2 cores)")
    for name in trees:
        p99 = float(np.median([m["p99"] for m in res[name]]))
        print(f"rt_thread_late_p99_{name}: {p99:.3f} ms (median of {rounds} rounds of {seconds:g} s)")
        print(f"rt_thread_late_max_{name}: {max(m['max'] for m in res[name]):.3f} ms")
    if rev is not None:
        ratio = np.median([a["p99"] / b["p99"] for a, b in zip(res[rev], res["this"])])
        print(f"rt_thread_late_p99_{rev}_over_this: {ratio:.1f} x (median of the rounds' ratios)")


if __name__ == "__main__":
    main(sys.argv[1:])
