"""Time one classic DWA step: >= 1000 velocity samples, a 3 s horizon at 0.1 s steps, a 120-line scan.

The vectorised step (omnilab.planning.dwa.dwa_plan) is compared in the same run with a
straightforward per-sample Python loop doing the same step (kept below as the reference): the
same window, dist in closed form per sample, Eq. 1, the three terms, normalisation, smoothing and
choice. Both must choose the same sample. Typical steps: the exact scans at every 10th control
tick of a closed-loop DWA run on a random challenge layout (seed 7); the hardest step: the free
pose of that layout with the most scan points within the DWA's reach. Candidate trajectories are
computed on demand (they are for drawing); their cost is printed separately, and so is the cost of
the closed-form collision distances alone (dwa_step_arc_ms_median, part of the step).

Run: .venv/bin/python benchmarks/dwa_step.py
"""

from __future__ import annotations

import math
import time

import numpy as np

from omnilab.geometry import Pose2
from omnilab.planning.base import VelocityLimits
from omnilab.planning.dwa import (
    DWAParams,
    arc_collision_distance,
    dwa_plan,
    dynamic_window,
    normalise,
    obstacle_points,
    smooth,
    window_samples,
)
from omnilab.scan import Scan, line_angles
from omnilab.sim.field import exact_ranges, generate_layout


def loop_arc_distance(speed, omega, direction, points, radius, max_length):
    """Per-sample dist(v, omega): one circle (or line) against all points."""
    if points.shape[0] == 0:
        return math.inf
    if (np.hypot(points[:, 0], points[:, 1]) <= radius).any():
        return 0.0
    if speed <= 0:
        return math.inf
    c, s = math.cos(direction), math.sin(direction)
    px = points[:, 0] * c + points[:, 1] * s
    py = -points[:, 0] * s + points[:, 1] * c
    k = omega / speed
    if abs(k) * max_length < 1e-5:
        inband = np.abs(py) <= radius
        x_hit = px - np.sqrt(np.maximum(radius**2 - py**2, 0.0))
        ok = inband & (x_hit >= 0)
        d = float(x_hit[ok].min()) if ok.any() else math.inf
    else:
        big_r = 1.0 / k
        rho = np.hypot(px, py - big_r)
        ok = np.abs(rho - abs(big_r)) <= radius
        if not ok.any():
            return math.inf
        cos_half = (big_r**2 + rho[ok] ** 2 - radius**2) / (2 * abs(big_r) * rho[ok])
        half = np.arccos(np.clip(cos_half, -1, 1))
        delta = np.mod(np.arctan2(px[ok], -math.copysign(1.0, big_r) * (py[ok] - big_r)), 2 * math.pi)
        d = float(abs(big_r) * np.maximum(delta - half, 0.0).min())
    return d if d <= max_length else math.inf


def loop_step(scan, goal, vel, dt, params, limits):
    """The reference: the same DWA step, one velocity sample at a time."""
    window = dynamic_window(vel, dt, params, limits)
    samples, shape = window_samples(window, params)
    pts = np.vstack([scan.points(), scan.boundary_points()]) if params.use_boundary else scan.points()
    look = limits.max_speed * params.predict_time
    n = samples.shape[0]
    heading, clearance, velocity, admissible = (np.zeros(n) for _ in range(4))
    for i in range(n):
        vx, vy, w = samples[i]
        speed = math.hypot(vx, vy)
        direction = math.atan2(vy, vx) if speed > 0 else 0.0
        d = min(loop_arc_distance(speed, w, direction, pts, params.radius, look), look)
        arc_angle = d * abs(w) / speed if speed > 0 else math.inf
        t_r = dt + params.brake_delay if params.hold_period else 0.0
        admissible[i] = (speed * t_r + speed**2 / (2 * limits.max_accel) <= d + 1e-12
                         and abs(w) * t_r + w**2 / (2 * limits.max_alpha) <= arc_angle + 1e-12
                         and speed <= limits.max_speed + 1e-9)
        tau = dt + 0.5 * max(speed / limits.max_accel, abs(w) / limits.max_alpha)
        th = w * tau
        chord = tau * (math.sin(th / 2) / (th / 2) if th != 0 else 1.0)
        x = chord * (math.cos(th / 2) * vx - math.sin(th / 2) * vy)
        y = chord * (math.sin(th / 2) * vx + math.cos(th / 2) * vy)
        theta = math.atan2(goal[1] - y, goal[0] - x) - (th + direction)
        theta = (theta + math.pi) % (2 * math.pi) - math.pi
        heading[i] = 180.0 - math.degrees(abs(theta))
        clearance[i] = d
        velocity[i] = speed
    mask = admissible.astype(bool)
    norm = np.stack([normalise(t, mask, params.normalise) for t in (heading, clearance, velocity)], axis=-1)
    weighted = norm @ np.array([params.alpha, params.beta, params.gamma])
    smoothed = smooth(weighted, mask, shape, params.sigma)
    return int(np.nanargmax(smoothed)) if mask.any() else -1


def median_ms(fn, reps, clock=time.perf_counter):
    """Median time (ms) of ``fn()`` over ``reps`` calls on ``clock``."""
    fn()
    times = []
    for _ in range(reps):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return 1e3 * float(np.median(times))


def cpu_ms(fn, reps):
    """Median CPU time (ms) of this process per call: on a shared, loaded machine the wall clock
    also counts the time the process waited for a core."""
    return median_ms(fn, reps, time.process_time)


def case(layout, pose, angles):
    """(scan, goal in the robot frame) at ``pose``."""
    ranges, boundary = exact_ranges(layout, pose, angles)
    return Scan(angles=angles, ranges=ranges, boundary=boundary), pose.to_local(layout.field.destination[None])[0]


def busiest_case(layout, params, limits, angles):
    """Among poses on a 0.1 m grid with at least 0.35 m of clearance, the one with the most scan
    points within the DWA's reach (the hardest step)."""
    best, best_n = None, -1
    for x in np.arange(-1.8, 1.81, 0.1):
        for y in np.arange(-1.2, 1.21, 0.1):
            scan, goal = case(layout, Pose2(float(x), float(y), 0.0), angles)
            if scan.nearest()[0] < 0.35:
                continue
            n = obstacle_points(scan, params, limits).shape[0]
            if n > best_n:
                best, best_n = (scan, goal), n
    return best


def time_case(scan, goal, vel, dt, params, holo, limits):
    """(step ms, step + trajectories ms, loop ms, holonomic step ms, same choice, points) medians."""
    _, dbg = dwa_plan(scan, goal, vel, dt, params, limits)
    same = loop_step(scan, goal, vel, dt, params, limits) == dbg.chosen
    return (median_ms(lambda scan=scan, goal=goal, vel=vel: dwa_plan(scan, goal, vel, dt, params, limits), 300),
            median_ms(lambda scan=scan, goal=goal, vel=vel: dwa_plan(scan, goal, vel, dt, params, limits)[1].trajectories, 100),
            median_ms(lambda scan=scan, goal=goal, vel=vel: loop_step(scan, goal, vel, dt, params, limits), 7),
            median_ms(lambda scan=scan, goal=goal, vel=vel: dwa_plan(scan, goal, vel, dt, holo, limits), 300),
            same, dbg.points.shape[0])


def arc_ms(scan, vel, dt, params, limits, reps):
    """Median time (ms) of the closed-form collision distances alone (samples x points) in a step."""
    samples, _ = window_samples(dynamic_window(vel, dt, params, limits), params)
    points = obstacle_points(scan, params, limits)
    speed = np.hypot(samples[:, 0], samples[:, 1])
    direction = np.where(speed > 0, np.arctan2(samples[:, 1], samples[:, 0]), 0.0)
    return median_ms(lambda: arc_collision_distance(speed, samples[:, 2], direction, points, params.radius,
                                                    params.look_ahead(limits)), reps)


def run_poses(layout, params, limits, every=10):
    """(pose, velocity) every ``every``-th control tick of a closed-loop DWA run on ``layout``."""
    from omnilab.planning.dwa import DWA
    from omnilab.runfile import RunConfig
    from omnilab.sim.trial import run_trial

    cfg = RunConfig(method="dwa", speed=limits.max_speed).updated(time_limit=30.0)
    result = run_trial(cfg, layout=layout, planner=DWA(params, limits))
    return [(Pose2(*result.poses[i]), result.commands[i - 1] if i else np.zeros(3))
            for i in range(0, len(result.poses), every)]


def main() -> None:
    limits = VelocityLimits()
    params = DWAParams(n_v=25, n_omega=41, predict_time=3.0, predict_dt=0.1)  # 1025 samples, 30 steps
    holo = DWAParams(holonomic=True, n_v=10, n_vy=10, n_omega=10, predict_time=3.0, predict_dt=0.1)
    layout = generate_layout(seed=7)
    angles = line_angles(120)
    dt = 0.1
    # typical steps: poses along a closed-loop run; the hardest: the pose with most points in reach
    run = [(case(layout, pose, angles), vel) for pose, vel in run_poses(layout, params, limits)]
    step_ms, step_cpu, holo_ms, traj_ms, arc_step_ms, points, same = [], [], [], [], [], [], True
    for (scan, goal), vel in run:
        _, dbg = dwa_plan(scan, goal, vel, dt, params, limits)
        points.append(dbg.points.shape[0])
        same &= loop_step(scan, goal, vel, dt, params, limits) == dbg.chosen
        step_ms.append(median_ms(lambda scan=scan, goal=goal, vel=vel: dwa_plan(scan, goal, vel, dt, params, limits), 50))
        step_cpu.append(cpu_ms(lambda scan=scan, goal=goal, vel=vel: dwa_plan(scan, goal, vel, dt, params, limits), 50))
        holo_ms.append(median_ms(lambda scan=scan, goal=goal, vel=vel: dwa_plan(scan, goal, vel, dt, holo, limits), 50))
        arc_step_ms.append(arc_ms(scan, vel, dt, params, limits, 50))
        traj_ms.append(median_ms(lambda scan=scan, goal=goal, vel=vel: dwa_plan(scan, goal, vel, dt, params, limits)[1].trajectories, 20))
    loop_ms = [median_ms(lambda scan=scan, goal=goal, vel=vel: loop_step(scan, goal, vel, dt, params, limits), 3)
               for (scan, goal), vel in run[:: max(1, len(run) // 5)]]
    loop_step_ms = [median_ms(lambda scan=scan, goal=goal, vel=vel: dwa_plan(scan, goal, vel, dt, params, limits), 50)
                    for (scan, goal), vel in run[:: max(1, len(run) // 5)]]
    busy_scan, busy_goal = busiest_case(layout, params, limits, angles)
    vel = np.array([0.2, 0.0, 0.1])
    busy = time_case(busy_scan, busy_goal, vel, dt, params, holo, limits)
    _, dbg = dwa_plan(busy_scan, busy_goal, vel, dt, params, limits)
    print(f"dwa_samples: {dbg.samples.shape[0]} samples")
    print(f"dwa_horizon_steps: {dbg.trajectories.shape[1]} steps")
    print(f"dwa_run_steps_timed: {len(run)} steps")
    print(f"dwa_points_in_reach_median: {np.median(points):.0f} points")
    print(f"dwa_same_choice_as_loop: {same and busy[4]}")
    print(f"dwa_step_ms_median: {np.median(step_ms):.3f} ms")
    print(f"dwa_step_ms_p90: {np.percentile(step_ms, 90):.3f} ms")
    print(f"dwa_step_cpu_ms_median: {np.median(step_cpu):.3f} ms")
    print(f"dwa_step_arc_ms_median: {np.median(arc_step_ms):.3f} ms")  # the collision distances alone
    print(f"dwa_step_with_trajectories_ms_median: {np.median(traj_ms):.3f} ms")
    print(f"dwa_holonomic_step_ms_median: {np.median(holo_ms):.3f} ms")
    print(f"dwa_busiest_points_in_reach: {busy[5]} points")
    print(f"dwa_busiest_step_ms_median: {busy[0]:.3f} ms")
    print(f"dwa_loop_ms_median: {np.median(loop_ms):.3f} ms")
    print(f"dwa_busiest_loop_ms_median: {busy[2]:.3f} ms")
    print(f"dwa_speedup_vs_loop: {np.median(loop_ms) / np.median(loop_step_ms):.1f} x")


if __name__ == "__main__":
    main()
