"""The dynamic window approach (Fox, Burgard and Thrun 1997; the paper's section 2.2.1, Eqs. 1-4).

Search space (Fox's section 4, the paper's Fig. 8):

- **Circular trajectories.** A velocity sample held constant moves the robot along a circle of
  curvature ``omega / v``. For the holonomic option a sample is (vx, vy, omega): the centre of the
  robot still runs on a circle of radius ``|v| / |omega|``, only starting in the direction of
  (vx, vy) instead of straight ahead. The footprint is a circle (radius ``robot_radius +
  safety_margin``), so it does not matter which way the body faces on that circle.
- **Admissible velocities** V_a (Eq. 1): ``v <= sqrt(2 dist(v, w) vdot_b)`` and
  ``|w| <= sqrt(2 gamma(v, w) wdot_b)``. ``dist(v, w)`` is the arc length along the circle to the
  first contact of the footprint with an obstacle point (the paper's Fig. 7: radius r and the
  angle gamma to the collision point). The paper and Fox write ``dist`` in both conditions; the
  angular one is only dimensionally sound with the arc *angle* gamma = dist / r, which is what is
  used here (rotation and translation brake together along the circle). ``vdot_b, wdot_b`` are
  the braking accelerations, taken from :class:`VelocityLimits`.
  Eq. 1 as printed assumes braking starts at once. A sampled controller holds the chosen velocity
  for the control period ``dt`` (and the scan is older still, the motors lag), so by default
  (``hold_period=True``) braking starts after ``t_r = dt + brake_delay``:
  ``v t_r + v^2 / (2 vdot_b) <= dist`` and ``|w| t_r + w^2 / (2 wdot_b) <= gamma``. With
  ``t_r >= dt`` a velocity admissible now leaves an admissible braking velocity in the next window,
  so the robot can always stop; ``hold_period=False`` is Eq. 1 exactly (and lets a 20 Hz robot
  arrive at a box 2-3 cm too fast).
- **Dynamic window** V_d (Eq. 2): the velocities reachable within one control period ``dt`` from
  the current velocity with the acceleration limits.
- V_r = V_s ∩ V_a ∩ V_d (Eq. 3), V_s being the velocity space the base can do.

Optimisation (Eq. 4): ``G = sigma(alpha heading + beta dist + gamma velocity)``. As in Fox
(section 5), each term is normalised to [0, 1] over V_r before weighting, and sigma smooths the
weighted sum over the velocity grid (a Gaussian, in grid cells, over V_r only). ``heading = 180 -
|theta|`` in degrees (the paper's Fig. 9), theta the angle of the target relative to the robot's
heading at the predicted pose. By default (``heading_at="brake"``) the pose is Fox's: after one
control period at the sample, then braking with the maximal decelerations along the same circle;
``heading_at="horizon"`` evaluates it at the end of the prediction time instead, as many later
implementations do. As in Fox, ``dist`` is measured along the whole curvature of a sample, whatever
its speed, up to the look-ahead ``L = max_speed * predict_time`` (Fox's "large constant" for a
curvature that meets nothing); so the prediction time sets how far ahead obstacles count.
Normalisation (``normalise="sum"``, default) divides each term by its sum over V_r, so that each
weight is the share of its term whatever the window's speed; ``"minmax"`` maps each term's range
over V_r onto [0, 1] (this over-amplifies tiny differences in dist, e.g. stopping vs creeping).

The collision distance is computed in closed form for circles against points (a point is hit when
its distance to the turning centre lies within ``|R| ± radius``; the angle along the arc to first
contact follows from the triangle centre-robot-point), vectorised as samples x points. Only points
within ``L + radius`` of the robot can be reached within the look-ahead, so farther scan points are
dropped exactly. Candidate trajectories over the horizon (samples x horizon steps) are in the debug
record for drawing.

When nothing in the window is admissible, the planner brakes as hard as the limits allow (the
reference notes' pitfall: never take the "least bad" colliding sample).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from omnilab.params import Params, ParamsError, check_finite, check_nonnegative, check_positive
from omnilab.planning.base import Command, PlanResult, VelocityLimits, limit_command
from omnilab.scan import Scan

Array = NDArray[np.float64]

STRAIGHT_EPS = 1e-5  # |curvature| * look-ahead below which an arc is treated as a straight line


@dataclass(frozen=True)
class DWAParams(Params):
    """Parameters of the classic DWA. Weights default to Fox 1997 (alpha 2, beta 0.2, gamma 0.2)."""

    alpha: float = 2.0  # 1, weight of the heading term (Eq. 4)
    beta: float = 0.2  # 1, weight of the clearance term dist (Eq. 4)
    gamma: float = 0.2  # 1, weight of the velocity term (Eq. 4)
    sigma: float = 1.0  # grid cells, std of Fox's smoothing of the weighted sum (0 = off)
    n_v: int = 11  # samples of the forward speed v (vx) across the window
    n_vy: int = 7  # samples of the lateral speed vy across the window (holonomic only)
    n_omega: int = 21  # samples of the angular speed omega across the window
    predict_time: float = 3.0  # s, prediction horizon: look-ahead L = max_speed * predict_time
    predict_dt: float = 0.1  # s, time step of the candidate trajectories in the debug record
    robot_radius: float = 0.225  # m, circular footprint (half the 0.45 m robot)
    safety_margin: float = 0.02  # m, added to robot_radius for collision checks
    holonomic: bool = False  # sample (vx, vy, omega) instead of Fox's (v, omega)
    min_vx: float | None = None  # m/s, lowest vx in V_s; None = 0 (differential) / -max_speed (holonomic)
    heading_at: Literal["brake", "horizon"] = "brake"  # where theta is evaluated (see module doc)
    normalise: Literal["sum", "minmax"] = "sum"  # how each term is normalised over V_r
    use_boundary: bool = True  # the red boundary lines count as obstacles
    goal_tolerance: float = 0.05  # m, within this distance of the goal the planner brakes
    hold_period: bool = True  # Eq. 1 with braking after dt + brake_delay (False: Eq. 1 as printed)
    brake_delay: float = 0.1  # s, scan age and motor lag before braking starts (hold_period only)

    def __post_init__(self) -> None:
        for name in ("alpha", "beta", "gamma", "sigma", "safety_margin", "goal_tolerance", "brake_delay"):
            check_nonnegative(name, getattr(self, name))
        for name in ("predict_time", "predict_dt", "robot_radius"):
            check_positive(name, getattr(self, name))
        for name in ("n_v", "n_vy", "n_omega"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ParamsError(f"{name} must be an integer >= 1, got {value!r}")
        if self.predict_dt > self.predict_time:
            raise ParamsError(f"predict_dt must be <= predict_time, got {self.predict_dt} > {self.predict_time}")
        if self.min_vx is not None:
            check_finite("min_vx", self.min_vx)
        if self.normalise not in ("sum", "minmax"):
            raise ParamsError(f"normalise must be 'sum' or 'minmax', got {self.normalise!r}")
        if self.heading_at not in ("brake", "horizon"):
            raise ParamsError(f"heading_at must be 'brake' or 'horizon', got {self.heading_at!r}")
        if self.alpha + self.beta + self.gamma <= 0:
            raise ParamsError("alpha, beta and gamma must not all be 0")

    @property
    def radius(self) -> float:
        """m, radius used for collision checks."""
        return self.robot_radius + self.safety_margin

    def look_ahead(self, limits: VelocityLimits) -> float:
        """m, the longest arc searched for collisions, L = max_speed predict_time (Fox's dist cap)."""
        return limits.max_speed * self.predict_time

    def vx_min(self, limits: VelocityLimits) -> float:
        if self.min_vx is not None:
            return float(min(self.min_vx, limits.max_speed))
        return -limits.max_speed if self.holonomic else 0.0


@dataclass(frozen=True, eq=False)
class DynamicWindow:
    """V_d ∩ V_s bounds, per axis (vx m/s, vy m/s, omega rad/s), and the current velocity."""

    lo: Array  # (3,)
    hi: Array  # (3,)
    current: Array  # (3,)


def dynamic_window(velocity: Array, dt: float, params: DWAParams, limits: VelocityLimits) -> DynamicWindow:
    """The dynamic window V_d (Eq. 2) around ``velocity`` (3,) clipped to the box of V_s.

    ``[v_a - vdot dt, v_a + vdot dt] x [w_a - wdot dt, w_a + wdot dt]``; the classic (differential)
    window has vy = 0. If the current velocity lies outside V_s the window collapses onto the
    nearest reachable edge of V_s.
    """
    cur = np.asarray(velocity, dtype=float).reshape(3).copy()
    if not params.holonomic:
        cur[1] = 0.0
    dv, dw = limits.max_accel * dt, limits.max_alpha * dt
    vs_lo = np.array([params.vx_min(limits), -limits.max_speed if params.holonomic else 0.0, -limits.max_omega])
    vs_hi = np.array([limits.max_speed, limits.max_speed if params.holonomic else 0.0, limits.max_omega])
    lo = np.maximum(cur - [dv, dv, dw], vs_lo)
    hi = np.minimum(cur + [dv, dv, dw], vs_hi)
    bad = lo > hi
    edge = np.clip(np.where(cur > vs_hi, vs_hi, vs_lo), vs_lo, vs_hi)
    lo = np.where(bad, edge, lo)
    hi = np.where(bad, edge, hi)
    return DynamicWindow(lo=lo, hi=hi, current=cur)


def _axis(lo: float, hi: float, n: int, current: float) -> Array:
    if n == 1:
        return np.array([float(np.clip(current, lo, hi))])
    return np.linspace(lo, hi, n)


def window_samples(window: DynamicWindow, params: DWAParams) -> tuple[Array, tuple[int, int, int]]:
    """The velocity grid over the window: samples (S, 3) (vx, vy, omega) and the grid shape
    (n_vx, n_vy, n_omega) with S = n_vx n_vy n_omega, in C order."""
    n_vy = params.n_vy if params.holonomic else 1
    axes = [_axis(window.lo[i], window.hi[i], n, window.current[i])
            for i, n in enumerate((params.n_v, n_vy, params.n_omega))]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    shape = (axes[0].size, axes[1].size, axes[2].size)
    return grid.reshape(-1, 3), shape


def obstacle_points(scan: Scan, params: DWAParams, limits: VelocityLimits) -> Array:
    """(P, 2) robot-frame points (m) that can be reached within the look-ahead: obstacles and,
    with ``use_boundary``, the boundary lines; farther points cannot be touched (chord <= arc)."""
    pts = scan.points()
    if params.use_boundary:
        pts = np.vstack([pts, scan.boundary_points()])
    reach = params.look_ahead(limits) + params.radius
    return pts[np.einsum("ij,ij->i", pts, pts) <= reach * reach]


def arc_collision_distance(speed: Array, omega: Array, direction: Array | None, points: Array,
                           radius: float, max_length: float | Array) -> Array:
    """Arc length (m) along each circular trajectory to the first contact with a point.

    speed (S,) m/s >= 0 and omega (S,) rad/s of each sample; direction (S,) rad the initial
    direction of travel in the robot frame (``None`` or 0 for a differential robot,
    atan2(vy, vx) for a holonomic one); points (P, 2) m in the robot frame; contact = a point
    within ``radius`` (m) of the robot's centre. Returns (S,): 0 if a point is already inside the
    footprint, ``inf`` if there is no contact within ``max_length`` (m, scalar or (S,)) of arc or
    the sample does not translate (rotation in place).

    Closed form: on a circle of signed radius R (centre (0, R) in the frame of travel) a point at
    distance rho from the centre is touched iff ``| rho - |R| | <= radius``; the robot is then
    within ``radius`` of it while the angle between them, seen from the centre, is below
    ``arccos((R^2 + rho^2 - radius^2) / (2 |R| rho))``, computed without cancellation as
    ``2 asin(sqrt((radius^2 - e^2) / (4 |R| rho)))`` with ``e = rho - |R| = (|p|^2 - 2 R y) /
    (rho + |R|)``, which keeps float32 (used for the samples x points arrays, for speed) accurate to
    about 1e-7 of the arc length even for nearly straight arcs. On a straight line the first
    contact is at ``x - sqrt(radius^2 - y^2)``.
    """
    speed = np.asarray(speed, dtype=float).reshape(-1)
    omega = np.asarray(omega, dtype=float).reshape(-1)
    n = speed.shape[0]
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    dist = np.full(n, np.inf)
    if points.shape[0] == 0:
        return dist
    r2 = radius * radius
    if bool((np.einsum("ij,ij->i", points, points) <= r2).any()):
        return np.zeros(n)
    moving = speed > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(moving, omega / np.where(moving, speed, 1.0), 0.0)  # curvature, 1/m
    max_length = np.broadcast_to(np.asarray(max_length, dtype=float), (n,))
    straight = moving & (np.abs(k) * max_length < STRAIGHT_EPS)
    curved = moving & ~straight
    if direction is None or not np.any(direction):
        px_all, py_all = points[None, :, 0], points[None, :, 1]  # (1, P)
        rotated = False
    else:
        c = np.cos(direction).astype(np.float32)[:, None]
        sn = np.sin(direction).astype(np.float32)[:, None]
        x32, y32 = points[None, :, 0].astype(np.float32), points[None, :, 1].astype(np.float32)
        px_all = x32 * c + y32 * sn  # (S, P) in the frame of travel (float32, as below)
        py_all = y32 * c - x32 * sn
        rotated = True
    if straight.any():
        px = px_all[straight] if rotated else px_all
        py = py_all[straight] if rotated else py_all
        half = np.sqrt(np.maximum(r2 - py * py, 0.0))
        hit = (np.abs(py) <= radius) & (px - half >= 0)
        s_line = np.where(hit, px - half, np.inf)
        dist[straight] = np.broadcast_to(s_line, (int(straight.sum()), points.shape[0])).min(axis=1)
    if curved.any():
        f32 = np.float32  # the stable form below is accurate to ~1e-7 of the arc length in float32
        px = (px_all[curved] if rotated else px_all).astype(f32)
        py = (py_all[curved] if rotated else py_all).astype(f32)
        radius_c = 1.0 / k[curved]  # (C,) signed radius, m; centre at (0, R)
        abs_r = np.abs(radius_c).astype(f32)[:, None]
        two_r = (2.0 * radius_c).astype(f32)[:, None]
        sign_r = np.sign(radius_c).astype(f32)[:, None]
        p2 = px * px + py * py
        with np.errstate(divide="ignore", invalid="ignore"):  # in place: few (C, P) temporaries
            # the point seen from the centre: (px, x_c), x_c along the start's radial direction; -x_c:
            neg_xc = np.multiply(sign_r, py)
            neg_xc -= abs_r
            rho = np.multiply(neg_xc, neg_xc)
            rho += px * px
            np.sqrt(rho, out=rho)
            # e = rho - |R| without cancellation: (rho^2 - R^2) / (rho + |R|), rho^2 - R^2 = |p|^2 - 2 R py
            e = np.multiply(two_r, py)
            np.subtract(p2, e, out=e)
            tmp = np.add(rho, abs_r)
            e /= tmp
            # contact half-angle 2 asin(sqrt(q)), q = (radius^2 - e^2) / (4 |R| rho); NaN off the
            # swept band | rho - |R| | <= radius, and fmin skips NaN
            np.multiply(e, e, out=e)
            np.subtract(f32(r2), e, out=e)
            np.multiply(rho, 4.0 * abs_r, out=tmp)
            e /= tmp
            np.minimum(e, f32(1.0), out=e)
            np.sqrt(e, out=e)
            half_angle = np.arcsin(e, out=e)
            # angle in [0, 2 pi), seen from the centre, from the start to the point, in the direction of travel
            psi = np.arctan2(-px, neg_xc, out=tmp)
            psi += f32(np.pi)
            half_angle *= 2.0
            psi -= half_angle
            first = np.fmin.reduce(psi, axis=1).astype(float)
        first = np.where(np.isnan(first), np.inf, first)
        dist[curved] = np.abs(radius_c) * np.maximum(first, 0.0)
    return np.where(dist <= max_length, dist, np.inf)


def _pose_parts(samples: Array, tau: Array) -> tuple[Array, Array, Array]:
    samples = np.asarray(samples, dtype=float).reshape(-1, 3)
    tau = np.asarray(tau, dtype=float)
    shape = (-1,) + (1,) * max(tau.ndim - 1, 0)
    vx, vy, w = (samples[:, i].reshape(shape) for i in range(3))
    theta = w * tau
    half = 0.5 * theta
    chord = tau * np.sinc(half / np.pi)
    c, s = np.cos(half), np.sin(half)
    return chord * (c * vx - s * vy), chord * (s * vx + c * vy), theta


def poses_after(samples: Array, tau: Array) -> Array:
    """Robot-frame poses (x m, y m, theta rad) after holding each sample (S, 3) for ``tau`` s.

    ``tau`` broadcasts against (S, ...): (S,) gives (S, 3), (1, H) gives (S, H, 3). Closed form of
    the circular motion: the displacement is ``tau sinc(theta/2) Rot(theta/2) (vx, vy)``.
    """
    return np.stack(np.broadcast_arrays(*_pose_parts(samples, tau)), axis=-1)


def trajectories(samples: Array, params: DWAParams) -> Array:
    """Candidate trajectories (S, H, 3) robot-frame poses at t = predict_dt, 2 predict_dt, ...,
    predict_time (H steps)."""
    h = max(1, int(round(params.predict_time / params.predict_dt)))
    t = params.predict_dt * np.arange(1, h + 1)
    return poses_after(samples, t[None, :])


@dataclass(frozen=True, eq=False)
class SampleTerms:
    """Raw per-sample quantities (S,) of Eqs. 1 and 4, before normalisation."""

    dist: Array  # m, arc length to the first collision, inf = none within the look-ahead L
    clearance: Array  # m, dist capped at the look-ahead (Fox's dist term)
    admissible: Array  # bool, Eq. 1 (with the hold time, see module doc)
    theta: Array  # rad, angle of the target relative to the heading at the predicted pose
    heading: Array  # deg, 180 - |theta| (Fig. 9)
    velocity: Array  # m/s, translational speed of the sample


def evaluate_samples(samples: Array, points: Array, goal_robot: Array, dt: float, params: DWAParams,
                     limits: VelocityLimits) -> SampleTerms:
    """dist, admissibility (Eq. 1, with the hold of ``hold_period``) and the raw heading and
    velocity terms for samples (S, 3); ``dt`` s the control period."""
    samples = np.asarray(samples, dtype=float).reshape(-1, 3)
    vx, vy, w = samples[:, 0], samples[:, 1], samples[:, 2]
    speed = np.hypot(vx, vy)
    direction = np.where(speed > 0, np.arctan2(vy, vx), 0.0)
    look = params.look_ahead(limits)
    dist = arc_collision_distance(speed, w, direction, points, params.radius, look)
    d = np.minimum(dist, look)
    with np.errstate(divide="ignore", invalid="ignore"):
        arc_angle = np.where(speed > 0, d * np.abs(w) / np.where(speed > 0, speed, 1.0), np.inf)
    t_r = dt + params.brake_delay if params.hold_period else 0.0  # s before braking starts
    tol = 1e-12
    admissible = (speed * t_r + speed * speed / (2.0 * limits.max_accel) <= d + tol) & (
        np.abs(w) * t_r + w * w / (2.0 * limits.max_alpha) <= arc_angle + tol)
    if params.heading_at == "brake":
        t_brake = np.maximum(speed / limits.max_accel, np.abs(w) / limits.max_alpha)
        tau = dt + 0.5 * t_brake  # constant velocity for dt, then braking along the same circle
    else:
        tau = np.full(speed.shape, params.predict_time)
    x, y, turned = _pose_parts(samples, tau)
    g = np.asarray(goal_robot, dtype=float).reshape(2)
    motion = turned + direction  # heading of travel at the predicted pose
    theta = np.arctan2(g[1] - y, g[0] - x) - motion
    theta = (theta + np.pi) % (2.0 * np.pi) - np.pi
    heading = 180.0 - np.degrees(np.abs(theta))
    return SampleTerms(dist=dist, clearance=d, admissible=admissible, theta=theta, heading=heading,
                       velocity=speed)


def normalise(x: Array, mask: Array, how: str = "sum") -> Array:
    """A term normalised over the samples in ``mask`` (V_r), 0 elsewhere: ``x / sum(x)``
    (``how="sum"``) or ``(x - min) / (max - min)`` (``"minmax"``); 0 where the term is all 0 or
    constant, respectively. Terms are >= 0."""
    if how == "sum":
        m = mask.astype(float)
        total = float(np.dot(x, m))
        return x * (m / total) if total > 1e-12 else np.zeros(x.shape)
    out = np.zeros_like(x, dtype=float)
    if not mask.any():
        return out
    lo, hi = float(x[mask].min()), float(x[mask].max())
    if hi - lo > 1e-12:
        out[mask] = (x[mask] - lo) / (hi - lo)
    return out


def _blur(a: Array, sigma: float, first_axis: int = 0) -> Array:
    """Separable Gaussian blur (std ``sigma`` cells, truncated at 4 sigma as scipy) with zero
    padding, along every axis from ``first_axis`` on that is longer than 1 (one small matrix
    product per axis)."""
    radius = int(4.0 * sigma + 0.5)
    for axis in range(first_axis, a.ndim):
        n = a.shape[axis]
        if n == 1:
            continue
        i = np.arange(n)
        d = i[:, None] - i[None, :]
        kernel = np.exp(-0.5 * (d / sigma) ** 2) * (np.abs(d) <= radius)
        a = np.moveaxis(np.tensordot(kernel, a, axes=([1], [axis])), 0, axis)
    return a


def smooth(values: Array, mask: Array, shape: tuple[int, ...], sigma: float) -> Array:
    """Fox's sigma: Gaussian smoothing (std ``sigma`` grid cells) of ``values`` over the samples in
    ``mask`` only (normalised convolution over the velocity grid ``shape``); NaN outside the mask."""
    v = np.where(mask, values, 0.0).reshape(shape)
    if sigma > 0:
        both = _blur(np.stack([v, mask.astype(float).reshape(shape)]), sigma, first_axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = both[0] / both[1]
    else:
        out = v
    return np.where(mask, out.reshape(-1), np.nan)


@dataclass(frozen=True, eq=False)
class DWADebug:
    """Everything one DWA step computed (S samples)."""

    window: DynamicWindow
    samples: Array  # (S, 3) vx m/s, vy m/s, omega rad/s
    grid_shape: tuple[int, int, int]  # (n_vx, n_vy, n_omega), samples in C order
    terms: SampleTerms
    in_vs: Array  # (S,) bool, inside V_s (the speed disc for holonomic samples)
    reachable: Array  # (S,) bool, V_r = V_s ∩ V_a ∩ V_d
    normalised: Array  # (S, 3) heading, dist, velocity terms normalised over V_r
    objective: Array  # (S,) alpha h + beta d + gamma v, NaN outside V_r
    smoothed: Array  # (S,) G = sigma(objective), NaN outside V_r
    chosen: int  # index of the chosen sample, -1 when braking
    braking: bool  # nothing admissible (or goal reached): brake as hard as the limits allow
    command: Array  # (3,) commanded (vx, vy, omega) before limit_command
    points: Array  # (P, 2) m, the obstacle points used (robot frame)
    params: DWAParams
    reason: str = ""  # why it braked, if it did

    @cached_property
    def trajectories(self) -> Array:
        """(S, H, 3) candidate trajectories, robot-frame poses over the horizon (computed on
        first use: they are for drawing, the decision uses the closed form)."""
        return trajectories(self.samples, self.params)

    @property
    def best_trajectory(self) -> Array | None:
        return None if self.chosen < 0 else self.trajectories[self.chosen]


def braking_velocity(velocity: Array, dt: float, limits: VelocityLimits) -> Array:
    """(3,) the velocity one control period of maximal deceleration away from ``velocity``:
    translation along its own direction and rotation each brought towards 0."""
    v = np.asarray(velocity, dtype=float).reshape(3)
    speed = float(np.hypot(v[0], v[1]))
    new_speed = max(0.0, speed - limits.max_accel * dt)
    out = np.zeros(3)
    if speed > 0:
        out[:2] = v[:2] * (new_speed / speed)
    out[2] = np.sign(v[2]) * max(0.0, abs(v[2]) - limits.max_alpha * dt)
    return out


def dwa_plan(scan: Scan, goal_robot: Array, velocity_robot: Array, dt: float, params: DWAParams,
             limits: VelocityLimits) -> tuple[Command, DWADebug]:
    """One DWA control step (pure). ``goal_robot`` (2,) m, ``velocity_robot`` (3,) current
    (vx m/s, vy m/s, omega rad/s), ``dt`` s the control period."""
    goal = np.asarray(goal_robot, dtype=float).reshape(2)
    vel = np.asarray(velocity_robot, dtype=float).reshape(3)
    if not (np.isfinite(goal).all() and np.isfinite(vel).all()):
        raise ValueError(f"DWA: goal_robot and velocity_robot must be finite, got {goal}, {vel}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"DWA: dt must be a positive number of seconds, got {dt!r}")
    window = dynamic_window(vel, dt, params, limits)
    samples, shape = window_samples(window, params)
    points = obstacle_points(scan, params, limits)
    terms = evaluate_samples(samples, points, goal, dt, params, limits)
    in_vs = np.hypot(samples[:, 0], samples[:, 1]) <= limits.max_speed + 1e-9
    reachable = in_vs & terms.admissible
    how = params.normalise
    norm = np.stack([normalise(terms.heading, reachable, how), normalise(terms.clearance, reachable, how),
                     normalise(terms.velocity, reachable, how)], axis=-1)
    weighted = norm @ np.array([params.alpha, params.beta, params.gamma])
    objective = np.where(reachable, weighted, np.nan)
    smoothed = smooth(weighted, reachable, shape, params.sigma)
    reason = ""
    if float(np.hypot(*goal)) <= params.goal_tolerance:
        reason = "goal reached"
    elif not reachable.any():
        reason = "no admissible velocity in the dynamic window"
    if reason:
        chosen, braking = -1, True
        command = braking_velocity(window.current, dt, limits)
    else:
        chosen, braking = int(np.nanargmax(smoothed)), False
        command = samples[chosen].copy()
    debug = DWADebug(window=window, samples=samples, grid_shape=shape, terms=terms, in_vs=in_vs,
                     reachable=reachable, normalised=norm, objective=objective, smoothed=smoothed,
                     chosen=chosen, braking=braking, command=command, points=points,
                     params=params, reason=reason)
    return limit_command(command, limits), debug


class DWA:
    """The classic dynamic window approach as a :class:`~omnilab.planning.base.Planner`."""

    def __init__(self, params: DWAParams | None = None, limits: VelocityLimits | None = None,
                 name: str = "dwa") -> None:
        self.params = params if params is not None else DWAParams()
        self.limits = limits if limits is not None else VelocityLimits()
        self.name = name

    def reset(self) -> None:
        """DWA keeps no state between frames."""

    def step(self, scan: Scan, goal_robot: Array, velocity_robot: Array, dt: float) -> PlanResult:
        command, debug = dwa_plan(scan, goal_robot, velocity_robot, dt, self.params, self.limits)
        return PlanResult(command=command, debug=debug)
