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

**At speed** (ours, ``speed_rule="braking"``; the paper's fixed distances are the default). The
distances that matter for safety follow the braking distance at speed v, with a deceleration
``a = brake_fraction * max_accel`` and a reaction time of one control period plus ``latency``::

    b(v) = v t_r + v^2 / (2 a),   t_r = dt + latency

the slowing distance d_s becomes ``slow_distance + b(v_cruise)``; the speed never exceeds what
stops the robot before ``stop_distance`` from what is ahead. (:func:`braking_speed` of
``ahead - stop_distance``); window II reaches ``near_distance + b(|v_now|)``. With
``turn_time`` > 0 the speed drops before a sharp heading change: turning the velocity by
``delta`` takes a velocity change of ``2 v sin(delta / 2)``, reached at ``a`` within
``turn_time`` only for ``v <= a turn_time / (2 sin(delta / 2))``. With ``goal_slowdown`` the
speed stays within :func:`braking_speed` of the goal distance: the robot slows for the
destination and stops at it.

**Widening hysteresis** (ours; ``widen_after`` = ``narrow_after`` = 1 is the paper's rule, that
widens and turns back at once). Window I widens only after its sector has had no wide enough
area for ``widen_after`` frames in a row (until then its heading is the target direction and
window II finds the way); once widened, it turns back to its own sector only after that sector
has had an area for ``narrow_after`` frames in a row.

**Rotation** (ours, off by default: the paper's base translates without turning). The square
body sweeps a band 2 r (|cos theta| + |sin theta|) wide when it moves at ``theta`` from its
front: 2 r face on, 2 sqrt(2) r along a diagonal. With ``align_gain`` k > 0 the body turns
towards the nearest attitude that puts one of its four faces square to the heading:
``omega = omega_0 + k e``, ``e = theta - (pi/2) round(theta / (pi/2))`` in [-pi/4, pi/4], within
``max_alpha * dt`` of the current yaw rate. The headings the windows remember (the hysteresis)
are turned back by the yaw since the last step.

**Guards near the boxes** (ours, off by default). With ``face_guard_time`` tau > 0 the decided
velocity (Eq. 9's) closes on no scan point faster than the point's gap to the square body
over tau (:func:`guard_velocity`): beside a face the velocity slides along it instead of
pushing the face into the box, whatever heading window II chose. (When both edges of window
II's area bind, its heading is the middle of the crossed bounds, and that heading often has a
component towards a box a few centimetres beside the body: the contacts at 0.5-1 m/s.)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from omnilab.geometry import polar_to_cartesian
from omnilab.planning.base import Command, PlanResult, VelocityLimits, limit_command, make_record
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


def braking_distance(v: float, decel: float, reaction: float) -> float:
    """m, the distance to stop from ``v`` m/s: ``v reaction + v^2 / (2 decel)`` (decel m/s^2,
    reaction s)."""
    return v * reaction + v * v / (2.0 * decel)


def braking_speed(distance: float, decel: float, reaction: float) -> float:
    """m/s, the largest speed that stops within ``distance`` m (:func:`braking_distance`'s
    inverse; 0 for no distance)."""
    if distance <= 0.0:
        return 0.0
    return decel * (math.sqrt(reaction * reaction + 2.0 * distance / decel) - reaction)


def turn_speed(delta: float, decel: float, turn_time: float) -> float:
    """m/s, the largest speed whose velocity turns by ``delta`` rad within ``turn_time`` s at
    ``decel`` m/s^2: the change ``2 v sin(delta / 2)`` must be at most ``decel turn_time``."""
    chord = 2.0 * abs(math.sin(0.5 * delta))
    return math.inf if chord == 0.0 else decel * turn_time / chord


def guard_velocity(v: Array, d: Array, angles: Array, r: float, time: float, passes: int = 4) -> Array:
    """m/s, the velocity ``v`` (2,) limited so that the square body (half-side ``r`` m, faces
    along the robot frame's axes) closes on no point (distance ``d`` (M,) m, direction
    ``angles`` (M,) rad) faster than its gap over ``time`` s: the gap then shrinks no faster
    than exponentially with that time constant and never reaches zero.

    A point's gap is its distance from the square, ``g = |(max(|x| - r, 0), max(|y| - r, 0))|``,
    and ``n`` that vector's direction (a face's normal beside a face, from the corner beyond
    one); the body closes on it at ``v . n``, which must stay at most ``g / time``. The most
    violated of these half-planes is projected on, ``passes`` times (the velocity slides along
    the face), then what still closes too fast scales the whole velocity down. Points within the
    body (g = 0) and unmeasured lines do not count."""
    v = np.asarray(v, dtype=float).copy()
    d = np.asarray(d, dtype=float)
    ok = np.isfinite(d)
    x, y = polar_to_cartesian(d[ok], np.asarray(angles)[ok]).T
    ox, oy = np.sign(x) * np.maximum(np.abs(x) - r, 0.0), np.sign(y) * np.maximum(np.abs(y) - r, 0.0)
    g = np.hypot(ox, oy)
    keep = (g > 0.0) & (g < (math.hypot(v[0], v[1]) + 1e-9) * time)  # only these can bind
    if not keep.any():
        return v
    g, n = g[keep], np.column_stack([ox[keep], oy[keep]]) / g[keep, None]
    cap = g / time
    for _ in range(passes):
        excess = n @ v - cap
        k = int(np.argmax(excess))
        if excess[k] <= 1e-12:
            return v
        v = v - excess[k] * n[k]
    closing = n @ v
    worst = np.max(np.where(closing > 1e-12, closing / cap, 0.0))
    return v / worst if worst > 1.0 else v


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
    velocity of Eq. 9; ``goal_robot`` (2,) m, ``velocity_robot`` (3,) the current velocity,
    ``may_widen`` / ``keep_wide`` window I's widening (:func:`plan_windows`). Returns the
    record and whether window I's own sector had a wide enough area."""
    goal = np.asarray(goal_robot, dtype=float).reshape(2)
    vel = np.asarray(velocity_robot, dtype=float).reshape(3)
    gx, gy = goal.tolist()
    vx_now, vy_now, omega_now = vel.tolist()
    if not all(map(math.isfinite, (gx, gy, *vel.tolist()))):
        raise ValueError(f"goal_robot and velocity_robot must be finite, got {goal}, {vel}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    d = effective_ranges(scan, p.boundary_as_obstacle)
    dist_goal = math.hypot(gx, gy)
    theta_v = math.atan2(gy, gx)  # Eq. 13, signed
    braking = p.speed_rule == "braking"
    decel, reaction = p.brake_fraction * limits.max_accel, dt + p.latency
    cruise = min(p.speed, limits.max_speed)
    slow_distance, near_distance = p.slow_distance, p.near_distance
    if braking:  # the distances follow the braking distance
        slow_distance += braking_distance(cruise, decel, reaction)
        near_distance = min(p.far_distance, near_distance + braking_distance(math.hypot(vx_now, vy_now), decel,
                                                                           reaction))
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
    frac = min(max((ahead - p.stop_distance) / (slow_distance - p.stop_distance), 0.0), 1.0)
    speed = p.min_speed + (p.speed - p.min_speed) * frac
    if braking:  # stop before stop_distance from what is ahead
        speed = min(speed, max(p.min_speed, braking_speed(ahead - p.stop_distance, decel, reaction)))
    if p.turn_time > 0.0 and math.hypot(vx_now, vy_now) > 1e-6:  # slow before a sharp heading change
        delta = wrap(heading - math.atan2(vy_now, vx_now))
        speed = min(speed, max(p.min_speed, turn_speed(delta, decel, p.turn_time)))
    if p.goal_slowdown:  # slow for the destination and stop at it
        speed = min(speed, braking_speed(dist_goal, decel, reaction))
    if d[k_line] < p.slow_distance:  # never aim straight into a line blocked within d_s
        speed, fallback = 0.0, "blocked ahead"
    if dist_goal < p.goal_tolerance:
        speed, fallback = 0.0, "at goal"
    speed = min(speed, limits.max_speed)
    v_des = omni_velocity(heading, speed)  # Eq. 9
    if p.face_guard_time > 0.0 and speed > 0.0:  # slide along a face, never push it into a box
        v_des = guard_velocity(v_des, d, scan.angles, p.robot_half_width, p.face_guard_time)
    omega = p.omega
    if p.align_gain > 0.0 and speed > 0.0:  # turn a face square to the heading
        quarter = 0.5 * math.pi
        omega += p.align_gain * (heading - quarter * round(heading / quarter))
        if p.accel_window:
            step = limits.max_alpha * dt
            omega = min(max(omega, omega_now - step), omega_now + step)
    scored = tuple((w.name, i, a.width, a.cost, i == w.chosen) for w in (w1, w2) for i, a in enumerate(w.areas))
    return make_record(
        IDWADebug, goal_robot=goal, goal_distance=dist_goal, window1=w1, window2=w2, effective_ranges=d,
        theta_V=theta_v, theta_Vnew=heading, theta_min=theta_min, theta_R=theta_r, D_R=d_r,
        deflected=deflected, fallback=fallback, ahead_distance=ahead, speed=speed, v_desired=v_des,
        omega=omega, areas_scored=scored,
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
        scan = scan.for_planning()  # unusable lines: no freer than their neighbours (omnilab.scan)
        """The decision of one step (no command: :meth:`step` sends it, SPA protects it first)."""
        previous = self._previous
        if self.params.align_gain > 0.0 or self.params.omega != 0.0:  # the frame turned since
            yaw = float(np.asarray(velocity_robot, dtype=float).reshape(-1)[2]) * dt
            previous = (None if previous[0] is None else wrap(previous[0] - yaw),
                        None if previous[1] is None else wrap(previous[1] - yaw))
        p = self.params
        if self._wide:  # turn back once the sector has had an area narrow_after frames in a row
            may_widen, keep_wide = True, self._frames + 1 < p.narrow_after
        else:  # widen once it has had none widen_after frames in a row
            may_widen, keep_wide = self._frames + 1 >= p.widen_after, False
        dbg, narrow_found = idwa_plan(scan, goal_robot, velocity_robot, dt, p, self.limits, previous, may_widen,
                                      keep_wide)
        if dbg.window1.widened:
            self._frames = (self._frames + 1 if narrow_found else 0) if self._wide else 0
            self._wide = True
        else:
            self._frames = 0 if (narrow_found or self._wide) else self._frames + 1
            self._wide = False
        self._previous = (dbg.window1.heading if dbg.window1.chosen >= 0 else None,
                          dbg.theta_Vnew if dbg.window2.chosen >= 0 else None)
        return dbg

    def step(self, scan: Scan, goal_robot: Array, velocity_robot: Array, dt: float) -> PlanResult:
        dbg = self.plan(scan, goal_robot, velocity_robot, dt)
        vx, vy = dbg.v_desired.tolist()
        vel = np.asarray(velocity_robot, dtype=float).reshape(3)
        return PlanResult(command_of(vx, vy, dbg.omega, vel, dt, self.limits, self.params.accel_window), dbg)
