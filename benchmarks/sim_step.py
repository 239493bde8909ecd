"""Headless simulation speed: physics steps per second and the exact range sensor's scan time.

The world holds a random challenge layout (8 obstacles, goals, walls); the robot circles near the
start with a command that changes every step (free motion), and, separately, pushes against an
obstacle (a contact in every step). The scan time is compared, in the same run, with a straightforward
reference: one pymunk segment query per scan line in a Python loop.

Run: ``.venv/bin/python benchmarks/sim_step.py``; prints ``name: value unit`` lines (medians).
"""

from __future__ import annotations

import time

import numpy as np
import pymunk

from omnilab.geometry import Pose2
from omnilab.planning.base import Command
from omnilab.scan import line_angles
from omnilab.sim.field import generate_layout
from omnilab.sim.sensors import RangeSensor, RangeSensorParams
from omnilab.sim.world import CT_OBSTACLE, World

REPEATS = 7
STEPS = 2000  # per repeat: 10 s of simulated time at dt = 5 ms
SCANS = 200


def circle(k: int, dt: float) -> Command:
    """A circle of about 0.2 m radius around the start (kept clear of obstacles by the layout
    rules), with a lateral wobble: the robot keeps moving and never touches anything."""
    t = k * dt
    return Command(0.2, 0.05 * np.sin(1.5 * t), 1.0)


def push(k: int, dt: float) -> Command:
    """Straight at the nearest obstacle and keep pushing: contact callbacks every step."""
    return Command(0.3, 0.0, 0.0)


def time_steps(layout, path=circle, start=None) -> tuple[float, World]:
    world = World(layout, start=start, seed=0)
    dt = world.params.dt
    cmds = [path(k, dt) for k in range(STEPS)]  # commands change every step
    t0 = time.perf_counter()
    for c in cmds:
        world.step(c)
    return time.perf_counter() - t0, world


def reference_scan(world: World, angles: np.ndarray, max_range: float) -> np.ndarray:
    """Straightforward reference: one pymunk ray query per line, Python loop."""
    pose = world.pose
    out = np.full(angles.shape, np.inf)
    filt = pymunk.ShapeFilter()
    for i, a in enumerate(angles + pose.theta):
        end = (pose.x + max_range * np.cos(a), pose.y + max_range * np.sin(a))
        best = np.inf
        for h in world.space.segment_query((pose.x, pose.y), end, 0.0, filt):
            if h.shape.collision_type == CT_OBSTACLE:
                best = min(best, h.alpha * max_range)
        out[i] = best
    return out


def main() -> None:
    layout = generate_layout(2019)
    assert layout.n == 8
    step_s, moved = [], None
    for _ in range(REPEATS):
        elapsed, moved = time_steps(layout)
        step_s.append(elapsed / STEPS)
    dt = moved.params.dt
    step_med = float(np.median(step_s))
    # pushing against an obstacle from 0.1 m in front of it (contact after about 0.3 s)
    c = layout.centers[int(np.argmin(layout.centers[:, 0]))]
    touching = Pose2(c[0] - layout.size / 2 - 0.225 - 0.1, c[1], 0.0)
    push_s, pushed = [], None
    for _ in range(REPEATS):
        elapsed, pushed = time_steps(layout, push, touching)
        push_s.append(elapsed / STEPS)
    push_med = float(np.median(push_s))

    world = World(layout, seed=0)
    world.advance(Command(0.25, 0.0, 0.0), 1.0)
    sensor = RangeSensor(RangeSensorParams())
    angles = line_angles(120)
    fast = np.asarray(sensor.measure(world).ranges)
    ref = reference_scan(world, angles, 4.0)
    agree = bool(np.allclose(fast, ref, atol=1e-6))
    scan_t, ref_t = [], []
    for _ in range(SCANS):
        t0 = time.perf_counter()
        sensor.measure(world)
        scan_t.append(time.perf_counter() - t0)
    for _ in range(max(SCANS // 10, 5)):
        t0 = time.perf_counter()
        reference_scan(world, angles, 4.0)
        ref_t.append(time.perf_counter() - t0)
    scan_med, ref_med = float(np.median(scan_t)), float(np.median(ref_t))

    print(f"world: {layout.n} obstacles, dt = {dt * 1e3:.1f} ms, {STEPS} steps x {REPEATS}; circling robot "
          f"{len(moved.contacts)} contacts, pushing robot {len(pushed.contacts)} contact(s) and "
          f"in contact at the end: {pushed.in_contact}; scan agrees with pymunk queries: {agree}")
    print(f"sim_step_us_median: {step_med * 1e6:.1f} us")
    print(f"sim_steps_per_s: {1.0 / step_med:.0f} steps/s")
    print(f"sim_realtime_factor: {dt / step_med:.1f} x")
    print(f"sim_steps_per_s_in_contact: {1.0 / push_med:.0f} steps/s")
    print(f"range_scan_us_median: {scan_med * 1e6:.1f} us")
    print(f"range_scan_reference_us_median: {ref_med * 1e6:.1f} us")
    print(f"range_scan_speedup_vs_reference: {ref_med / scan_med:.1f} x")


if __name__ == "__main__":
    main()
