"""One IDWA step: the target, both windows, the speed, Eq. 9's velocity, then the command.

The omnidirectional platform moves in any direction without turning, so the decision is only a
direction ``theta`` and a speed ``v`` (Fig. 16), converted to the robot frame by Eq. (9) in our
convention (x forward, y left, counter-clockwise positive)::

    vx = |v| cos(theta),   vy = |v| sin(theta)

(the paper writes y = |v| cos(theta) with its own axes). Our additions, documented here: the
windows' distances are capped at the goal distance plus r (an obstacle behind the target does
not block the way to it); the speed is the configured one, slowed linearly to ``min_speed``
when the nearest thing within +-``ahead_half_angle`` of the heading is nearer than
``slow_distance`` (d_s); the robot stops rather than drive at a line blocked within d_s.

**The command** (:func:`command_of`, the only place a command is limited): from the current
velocity only a (vx, vy) reachable within ``max_accel * dt`` (the paper's V_d), then
:func:`omnilab.planning.base.limit_command`. The IDWA as a planner sends its own decision
through it; SPA sends the APF-protected one (:mod:`omnilab.planning.spa`), so the IDWA's record
never holds a command that was not sent.

Our stages after the paper's step (braking, path speed, speed drops, widening hysteresis, face guard,
alignment) are in :mod:`omnilab.planning.idwa.stages`, each with its parameter set, all off by
default: :func:`idwa_plan` with the defaults is the paper's form.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from omnilab.planning.base import Command, PlanResult, VelocityLimits, limit_command, make_record
from omnilab.planning.idwa import stages
from omnilab.planning.idwa.areas import effective_ranges, wrap
from omnilab.planning.idwa.params import IDWAParams
from omnilab.planning.idwa.records import IDWADebug
from omnilab.planning.idwa.windows import Previous, plan_windows
from omnilab.scan import Scan

Array = NDArray[np.float64]


def omni_velocity(theta: float, v: float) -> Array:
    """Eq. (9) in the robot frame: direction ``theta`` (rad, CCW from the front) and speed ``v``
    (m/s) to (vx, vy) (2,) m/s."""
    return np.array([v * math.cos(theta), v * math.sin(theta)])


def velocity_step(vx: float, vy: float, vx_now: float, vy_now: float, max_accel: float,
                  dt: float) -> tuple[float, float]:
    """The dynamic window V_d (Eq. 3) of a translating omnidirectional base: the velocity
    (m/s) nearest the desired ``(vx, vy)`` reachable from ``(vx_now, vy_now)`` within
    ``max_accel`` (m/s^2) ``* dt`` (s)."""
    dvx, dvy = vx - vx_now, vy - vy_now
    n = math.hypot(dvx, dvy)
    lim = max_accel * dt
    if n > lim:
        dvx, dvy = dvx * (lim / n), dvy * (lim / n)
    return vx_now + dvx, vy_now + dvy


def velocity_window(v_des: Array, v_now: Array, max_accel: float, dt: float) -> Array:
    """:func:`velocity_step` on arrays: (2,) m/s."""
    return np.array(velocity_step(float(v_des[0]), float(v_des[1]), float(v_now[0]), float(v_now[1]),
                                  max_accel, dt))


def command_of(vx: float, vy: float, omega: float, velocity_robot: Array, dt: float, limits: VelocityLimits,
               accel_window: bool = True) -> Command:
    """What is sent for the velocity ``(vx, vy)`` m/s and rotation ``omega`` rad/s: within the
    velocity window of ``velocity_robot`` (3,) (when ``accel_window``), then within the limits."""
    if accel_window:
        vx_now, vy_now = float(velocity_robot[0]), float(velocity_robot[1])
        vx, vy = velocity_step(vx, vy, vx_now, vy_now, limits.max_accel, dt)
    return limit_command((vx, vy, omega), limits)  # type: ignore[arg-type]


def idwa_plan(scan: Scan, goal_robot: Array, velocity_robot: Array, dt: float, p: IDWAParams,
              limits: VelocityLimits, previous: Previous = (None, None), may_widen: bool = True,
              keep_wide: bool = False) -> tuple[IDWADebug, bool]:
    """One IDWA decision (pure): the two windows, the heading (Eqs. 12-14), the speed and the
    velocity of Eq. 9, with our stages (:mod:`~omnilab.planning.idwa.stages`) where they are on;
    ``goal_robot`` (2,) m, ``velocity_robot`` (3,) the current velocity, ``may_widen`` /
    ``keep_wide`` window I's widening (:func:`plan_windows`). Returns the record and whether
    window I's own sector had a wide enough area."""
    goal = np.asarray(goal_robot, dtype=float).reshape(2)
    vel = np.asarray(velocity_robot, dtype=float).reshape(3)
    gx, gy = goal.tolist()
    vx_now, vy_now, omega_now = vel.tolist()
    if not all(map(math.isfinite, (gx, gy, vx_now, vy_now, omega_now))):
        raise ValueError(f"goal_robot and velocity_robot must be finite, got {goal}, {vel}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    d = effective_ranges(scan, p.boundary_as_obstacle)
    dist_goal = math.hypot(gx, gy)
    theta_v = math.atan2(gy, gx)  # Eq. 13, signed
    decel, reaction = p.braking.brake_fraction * limits.max_accel, dt + p.braking.latency
    slow_distance, near_distance = stages.braking_distances(  # stage: braking (off: unchanged)
        p.braking, p.slow_distance, p.near_distance, p.far_distance, min(p.speed, limits.max_speed),
        math.hypot(vx_now, vy_now), decel, reaction)
    # Obstacles beyond the target do not block the way to it.
    far = min(p.far_distance, max(near_distance, dist_goal + p.robot_half_width))
    near = min(near_distance, max(2.0 * p.robot_half_width, dist_goal + p.robot_half_width))
    w1, w2, heading, fallback, ahead, k_line, narrow_found = plan_windows(
        d, scan.angles, far, near, theta_v, previous, p, may_widen, keep_wide)
    # Eq. 14's record: the window whose heading was deflected (II before I), else II's binding line.
    deflected, theta_min, d_r, w_ref = False, math.nan, math.inf, w2
    for w in (w2, w1):
        if w.chosen >= 0 and w.areas[w.chosen].deflected:
            deflected, w_ref = True, w
            break
    if w_ref.chosen >= 0:
        theta_min, d_r = w_ref.areas[w_ref.chosen].bind_angle, w_ref.areas[w_ref.chosen].bind_distance
    theta_r = abs(wrap(w_ref.target - theta_min)) if math.isfinite(theta_min) else math.nan
    # Speed: the configured speed, slowed when something is close ahead.
    free = math.nan
    if p.path_speed.rule == "free_run":  # stage: path speed, brake only for what lies on the path
        free = stages.free_run(d, scan.angles, heading, p.robot_half_width, p.path_speed.margin)
        if p.path_speed.along == "both" and math.hypot(vx_now, vy_now) > p.min_speed:  # where it is going now
            free = min(free, stages.free_run(d, scan.angles, math.atan2(vy_now, vx_now), p.robot_half_width,
                                             p.path_speed.margin))
        speed = max(p.min_speed, min(p.speed, stages.braking_speed(free - p.path_speed.stop_gap, decel, reaction)))
    else:
        frac = min(max((ahead - p.stop_distance) / (slow_distance - p.stop_distance), 0.0), 1.0)
        speed = p.min_speed + (p.speed - p.min_speed) * frac
        if p.braking.rule == "braking":  # stage: braking, stop before stop_distance from what is ahead
            speed = min(speed, max(p.min_speed, stages.braking_speed(ahead - p.stop_distance, decel, reaction)))
    drops = p.speed_drops
    if drops.turn_time > 0.0 and math.hypot(vx_now, vy_now) > 1e-6:  # stage: slow before a sharp turn
        delta = wrap(heading - math.atan2(vy_now, vx_now))
        speed = min(speed, max(p.min_speed, stages.turn_speed(delta, decel, drops.turn_time)))
    if drops.goal_slowdown:  # stage: slow for the destination and stop at it
        speed = min(speed, stages.braking_speed(dist_goal, decel, reaction))
    if d[k_line] < p.slow_distance:  # never aim straight into a line blocked within d_s
        speed, fallback = 0.0, "blocked ahead"
    if dist_goal < p.goal_tolerance:
        speed, fallback = 0.0, "at goal"
    speed = min(speed, limits.max_speed)
    v_des = omni_velocity(heading, speed)  # Eq. 9
    if p.face_guard.time > 0.0 and speed > 0.0:  # stage: slide along a face, never push it into a box
        v_des = stages.guard_velocity(v_des, d, scan.angles, p.robot_half_width, p.face_guard.time)
    omega = p.omega
    if p.alignment.gain > 0.0 and speed > 0.0:  # stage: turn a face square to the heading
        omega = stages.align_omega(omega, heading, p.alignment.gain, omega_now,
                                   limits.max_alpha * dt if p.accel_window else None)
    return make_record(
        IDWADebug, goal_robot=goal, goal_distance=dist_goal, window1=w1, window2=w2, effective_ranges=d,
        theta_V=theta_v, theta_Vnew=heading, theta_min=theta_min, theta_R=theta_r, D_R=d_r,
        deflected=deflected, fallback=fallback, ahead_distance=ahead, free_run=free, speed=speed, v_desired=v_des,
        omega=omega,
    ), narrow_found

class IDWA:
    """The improved DWA as a :class:`~omnilab.planning.base.Planner`; remembers the headings
    both windows chose last (the gap hysteresis)."""

    name = "idwa"

    def __init__(self, params: IDWAParams | None = None, limits: VelocityLimits | None = None) -> None:
        self.params = params or IDWAParams()
        self.limits = limits or VelocityLimits(max_speed=max(self.params.speed, 1e-3))
        self._previous: Previous = (None, None)
        self._wide = False  # window I is widened (the widening hysteresis' state)
        self._frames = 0  # frames in a row: without an area (narrow), with one (widened)

    def reset(self) -> None:
        self._previous = (None, None)
        self._wide, self._frames = False, 0

    def plan(self, scan: Scan, goal_robot: Array, velocity_robot: Array, dt: float) -> IDWADebug:
        """The decision of one step (no command: :meth:`step` sends it, SPA protects it first)."""
        scan = scan.for_planning()  # unusable lines: no freer than their neighbours (omnilab.scan)
        p, previous = self.params, self._previous
        if p.alignment.gain > 0.0 or p.omega != 0.0:  # the frame turned since
            yaw = float(np.asarray(velocity_robot, dtype=float).reshape(-1)[2]) * dt
            previous = (None if previous[0] is None else wrap(previous[0] - yaw),
                        None if previous[1] is None else wrap(previous[1] - yaw))
        may_widen, keep_wide = stages.widening_flags(p.widening, self._wide, self._frames)
        dbg, narrow_found = idwa_plan(scan, goal_robot, velocity_robot, dt, p, self.limits, previous, may_widen,
                                      keep_wide)
        self._wide, self._frames = stages.widening_next(self._wide, self._frames, dbg.window1.widened, narrow_found)
        self._previous = (dbg.window1.heading if dbg.window1.chosen >= 0 else None,
                          dbg.theta_Vnew if dbg.window2.chosen >= 0 else None)
        return dbg

    def step(self, scan: Scan, goal_robot: Array, velocity_robot: Array, dt: float) -> PlanResult:
        dbg = self.plan(scan, goal_robot, velocity_robot, dt)
        vx, vy = dbg.v_desired.tolist()
        vel = np.asarray(velocity_robot, dtype=float).reshape(3)
        return PlanResult(command_of(vx, vy, dbg.omega, vel, dt, self.limits, self.params.accel_window), dbg)
