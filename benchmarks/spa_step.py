"""Time of one SPA step (and one IDWA step) on 120-line scans from the simulator's exact sensor.

Scans: seed-0..4 layouts seen from 40 poses along the start-destination line (the real mix of
free areas). Reports medians over repeated steps (the machine is shared and noisy), and the CPU
time per SPA step (time.process_time, less sensitive to other processes). For the ratio
the benchmark keeps a straightforward reference of the width computation (Eq. 11 with Python
loops over the i*j line pairs of every free area), timed in the same run against the vectorised
:func:`omnilab.planning.idwa.chord_width` on the same areas, and the area-by-area
:func:`~omnilab.planning.idwa.free_areas_reference` against ``free_areas`` (one batch of every
area's geometry through the compiled kernels of :mod:`omnilab.planning.kernels`), and both
windows' looks of a step in Python (:func:`~omnilab.planning.idwa.plan_windows_reference`)
against the compiled :func:`~omnilab.planning.idwa.plan_windows` that SPA runs.

    .venv/bin/python benchmarks/spa_step.py
"""

from __future__ import annotations

import math
import time

import numpy as np

from omnilab.geometry import Pose2
from omnilab.planning.base import VelocityLimits
from omnilab.planning.idwa import (
    IDWA,
    chord_width,
    classify,
    effective_ranges,
    free_areas,
    free_areas_reference,
    plan_windows,
    plan_windows_reference,
)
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


def reference_width(r_right, a_right, r_left, a_left) -> float:
    best = math.inf
    for ri, ai in zip(r_right, a_right):
        for lj, aj in zip(r_left, a_left):
            best = min(best, math.sqrt(max(ri * ri + lj * lj - 2 * ri * lj * math.cos(aj - ai), 0.0)))
    return best


def cpu_ms_per_call(fn, items, repeat: int = 5) -> float:
    """Median over ``repeat`` passes of the CPU time (ms) per call: steadier than wall time on
    a shared machine."""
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
    spa = SPA(load_method_params("spa"), limits)
    idwa = IDWA(spa.params.idwa, limits)
    v0 = np.array([0.2, 0.0, 0.0])
    for scan, goal in cases[:10]:  # warm up
        spa.step(scan, goal, v0, 0.05)
    spa_ms = median_ms(lambda c: spa.step(c[0], c[1], v0, 0.05), cases)
    idwa_ms = median_ms(lambda c: idwa.step(c[0], c[1], v0, 0.05), cases)
    spa_cpu_ms = cpu_ms_per_call(lambda c: spa.step(c[0], c[1], v0, 0.05), cases * 5)
    # Eq. 11 on 15 x 15 line pairs (chord_lines = 15), vectorised against the reference loops.
    rng = np.random.default_rng(0)
    pairs = [(rng.uniform(0.3, 2.5, 15), -np.arange(1, 16) * 0.0524, rng.uniform(0.3, 2.5, 15),
              (8 + np.arange(15)) * 0.0524) for _ in range(50)]
    for p in pairs:
        assert abs(reference_width(*p) - chord_width(*p)[0]) < 1e-9
    ref_ms = median_ms(lambda p: reference_width(*p), pairs)
    vec_ms = median_ms(lambda p: chord_width(*p), pairs)
    # Free areas of window I: the compiled batch against the area-by-area numpy reference.
    p = spa.params.idwa
    windows = []
    for scan, goal in cases:
        d = effective_ranges(scan)
        runs = classify(d, p.far_distance, p)[1]
        t = float(np.arctan2(goal[1], goal[0]))
        windows.append((d, runs, p.far_distance, 0.0, scan.resolution, t, p.far_half_sector, t, p))
    fa_ms = median_ms(lambda w: free_areas(*w), windows)
    fa_ref_ms = median_ms(lambda w: free_areas_reference(*w), windows)
    # Both windows' looks of one step (SPA's parameters, no hysteresis).
    looks = [(w[0], cases[i][0].angles, p.far_distance, p.near_distance, w[5], (None, None), p)
             for i, w in enumerate(windows)]
    pw_ms = median_ms(lambda a: plan_windows(*a), looks)
    pw_ref_ms = median_ms(lambda a: plan_windows_reference(*a), looks)
    print(f"scans: {len(cases)} (120 lines each)")
    print(f"spa_step_ms_median: {spa_ms:.3f} ms")
    print(f"idwa_step_ms_median: {idwa_ms:.3f} ms")
    print(f"spa_step_cpu_ms_median: {spa_cpu_ms:.3f} ms (CPU time per step)")
    print(f"chord_width_ms_median: {vec_ms:.4f} ms")
    print(f"chord_width_reference_ms_median: {ref_ms:.4f} ms")
    print(f"chord_width_speedup: {ref_ms / vec_ms:.1f} x")
    print(f"free_areas_ms_median: {fa_ms:.3f} ms")
    print(f"free_areas_reference_ms_median: {fa_ref_ms:.3f} ms")
    print(f"free_areas_speedup: {fa_ref_ms / fa_ms:.2f} x")
    print(f"plan_windows_ms_median: {pw_ms:.3f} ms")
    print(f"plan_windows_reference_ms_median: {pw_ref_ms:.3f} ms")
    print(f"plan_windows_speedup: {pw_ref_ms / pw_ms:.2f} x")


if __name__ == "__main__":
    main()
