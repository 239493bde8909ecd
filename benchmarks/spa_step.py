"""Time of one SPA step on 120-line scans from the simulator's exact sensor, with the IDWA's
windows in their compiled twin (``IDWAParams.backend = "numba"``) and, beside it, in the readable
numpy form (the default) that the twin mirrors.

Scans: seed-0..4 layouts seen from 8 poses each along the start-destination line (the real mix
of free areas), planned with data/methods/spa.yaml. Reports medians over repeated steps (the
machine is shared and noisy) and the CPU time per step (``time.process_time``, less sensitive
to other processes); the goal is one SPA step with the twin within 0.2 ms.

    .venv/bin/python benchmarks/spa_step.py
"""

from __future__ import annotations

import math
import time

import numpy as np

from omnilab.geometry import Pose2
from omnilab.planning.base import VelocityLimits
from omnilab.planning.methods import load_method_params
from omnilab.planning.spa import SPA
from omnilab.scan import Scan, line_angles
from omnilab.sim.field import exact_ranges, generate_layout


def scans_and_goals() -> list[tuple[Scan, np.ndarray]]:
    out = []
    angles = line_angles(120)
    for seed in range(5):
        lay = generate_layout(seed)
        for x in np.linspace(-2.0, 1.8, 8):
            pose = Pose2(float(x), 0.1 * math.sin(3 * x), 0.0)
            r, b = exact_ranges(lay, pose, angles)
            out.append((Scan.from_ranges(r, b), pose.to_local(lay.field.destination[None])[0]))
    return out


def cpu_ms_per_call(fn, items, repeat: int = 5) -> float:
    """Median over ``repeat`` passes of the CPU time (ms) per call."""
    times = []
    for _ in range(repeat):
        t0 = time.process_time()
        for it in items:
            fn(it)
        times.append((time.process_time() - t0) / len(items))
    return 1e3 * float(np.median(times))


def median_ms(fn, items, repeat: int = 5) -> float:
    times = []
    for _ in range(repeat):
        for it in items:
            t0 = time.perf_counter()
            fn(it)
            times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main() -> None:
    cases = scans_and_goals()
    limits = VelocityLimits()
    params = load_method_params("spa")
    readable = SPA(params.replace(idwa=params.idwa.replace(backend="numpy")), limits)
    twin = SPA(params.replace(idwa=params.idwa.replace(backend="numba")), limits)
    v0 = np.array([0.2, 0.0, 0.0])
    for scan, goal in cases[:10]:  # warm up (and compile the twin, if not cached)
        readable.step(scan, goal, v0, 0.05)
        twin.step(scan, goal, v0, 0.05)
    twin_ms = median_ms(lambda c: twin.step(c[0], c[1], v0, 0.05), cases)
    twin_cpu_ms = cpu_ms_per_call(lambda c: twin.step(c[0], c[1], v0, 0.05), cases * 5)
    readable_ms = median_ms(lambda c: readable.step(c[0], c[1], v0, 0.05), cases)
    readable_cpu_ms = cpu_ms_per_call(lambda c: readable.step(c[0], c[1], v0, 0.05), cases * 2)
    print(f"scans: {len(cases)} (120 lines each)")
    print(f"spa_step_ms_median: {twin_ms:.3f} ms (windows: the compiled twin)")
    print(f"spa_step_cpu_ms_median: {twin_cpu_ms:.3f} ms (CPU time per step, twin)")
    print(f"spa_step_readable_ms_median: {readable_ms:.3f} ms (windows: the readable numpy form)")
    print(f"spa_step_readable_cpu_ms_median: {readable_cpu_ms:.3f} ms (CPU time per step, readable)")
    print(f"twin_speedup: {readable_cpu_ms / twin_cpu_ms:.1f} x")


if __name__ == "__main__":
    main()
