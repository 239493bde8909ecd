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
contact follows from the triangle centre-robot-point), vectorised as points x samples. Only points
within ``L + radius`` of the robot can be reached within the look-ahead, so farther scan points are
dropped exactly; likewise each turn is tested only against the points it can touch (its side of the
robot, and what a turn of its radius and look-ahead can reach). Candidate trajectories over the
horizon (samples x horizon steps) are in the debug record for drawing, computed when first asked for.

When nothing in the window is admissible, the planner brakes as hard as the limits allow (a
pitfall listed in docs/field-and-camera.md: never take the "least bad" colliding sample).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import NDArray

from omnilab.geometry import polar_to_cartesian, twist_motion
from omnilab.params import (
    Params,
    ParamsError,
    check_count,
    check_finite,
    check_nonnegative,
    check_positive,
)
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
            check_count(name, getattr(self, name))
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
    vs_lo = (params.vx_min(limits), -limits.max_speed if params.holonomic else 0.0, -limits.max_omega)
    vs_hi = (limits.max_speed, limits.max_speed if params.holonomic else 0.0, limits.max_omega)
    lo, hi = np.empty(3), np.empty(3)
    for i, (c, d, a, b) in enumerate(zip(cur.tolist(), (dv, dv, dw), vs_lo, vs_hi)):  # 3 axes: floats
        lo[i], hi[i] = max(c - d, a), min(c + d, b)
        if lo[i] > hi[i]:  # out of V_s by more than one period's acceleration: its nearest edge
            lo[i] = hi[i] = min(max(b if c > b else a, a), b)
    return DynamicWindow(lo=lo, hi=hi, current=cur)


def _axis(lo: float, hi: float, n: int, current: float) -> Array:
    """``n`` evenly spaced values from ``lo`` to ``hi`` (as ``np.linspace``, without its overhead);
    the current value clipped into [lo, hi] when ``n`` is 1."""
    if n == 1:
        return np.array([min(max(float(current), lo), hi)])  # np.clip(current, lo, hi)
    axis = np.arange(n, dtype=float)
    axis *= (hi - lo) / (n - 1)
    axis += lo
    axis[-1] = hi
    return axis


def window_samples(window: DynamicWindow, params: DWAParams) -> tuple[Array, tuple[int, int, int]]:
    """The velocity grid over the window: samples (S, 3) (vx, vy, omega) and the grid shape
    (n_vx, n_vy, n_omega) with S = n_vx n_vy n_omega, in C order."""
    n_vy = params.n_vy if params.holonomic else 1
    vx, vy, omega = (_axis(window.lo[i], window.hi[i], n, window.current[i])
                     for i, n in enumerate((params.n_v, n_vy, params.n_omega)))
    shape = (vx.size, vy.size, omega.size)
    grid = np.empty(shape + (3,))
    grid[..., 0] = vx[:, None, None]
    grid[..., 1] = vy[:, None]
    grid[..., 2] = omega
    return grid.reshape(-1, 3), shape


def obstacle_points(scan: Scan, params: DWAParams, limits: VelocityLimits) -> Array:
    """(P, 2) robot-frame points (m) that can be reached within the look-ahead: obstacles and,
    with ``use_boundary``, the boundary lines; farther points cannot be touched (chord <= arc)."""
    reach = params.look_ahead(limits) + params.radius
    ranges, angles = scan.ranges, scan.angles
    if params.use_boundary:  # as np.vstack([scan.points(), scan.boundary_points()]), in that order
        ranges, angles = np.concatenate([ranges, scan.boundary]), np.concatenate([angles, angles])
    near = ranges <= reach * (1.0 + 1e-9)  # finite and within reach; the exact test on x^2 + y^2 below
    pts = polar_to_cartesian(ranges[near], angles[near])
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
    (rho + |R|)``, which keeps float32 (used for the points x samples arrays, for speed) accurate to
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
    max_length = np.asarray(max_length, dtype=float)  # () or (S,), broadcasts against (S,)
    straight = moving & (np.abs(k) * max_length < STRAIGHT_EPS)
    curved = moving & ~straight
    # the points x samples arrays are laid out (P, S), points down, samples across: the reduction
    # over points is then an element-wise minimum of rows, much faster than one along short rows
    rotated = direction is not None and bool(np.asarray(direction).any())
    x64, y64 = points[:, :1], points[:, 1:]  # (P, 1)
    x32, y32 = x64.astype(np.float32), y64.astype(np.float32)
    if rotated:
        c_all = np.cos(direction).astype(np.float32)
        s_all = np.sin(direction).astype(np.float32)

    def travel_frame(which: Array) -> tuple[Array, Array]:
        """The points in the frame of travel of the samples ``which``: (P, 1) or (P, W) float32."""
        c, sn = c_all[which], s_all[which]
        return x32 * c + y32 * sn, y32 * c - x32 * sn

    if straight.any():
        px, py = travel_frame(straight) if rotated else (x64, y64)
        half = np.sqrt(np.maximum(r2 - py * py, 0.0))
        hit = (np.abs(py) <= radius) & (px - half >= 0)
        s_line = np.where(hit, px - half, np.inf)  # (P, W); (P, 1) unrotated: one line for all
        dist[straight] = s_line.min(axis=0) if rotated else s_line.min()
    if curved.any():
        radius_c = 1.0 / k[curved]  # (C,) signed radius, m; centre at (0, R)
        abs_r = np.abs(radius_c)
        if rotated:
            px, py = travel_frame(curved)
            py *= np.sign(radius_c).astype(np.float32)  # right turns mirrored onto left turns (exact)
            first = _first_contact_angle(px, py, abs_r, r2)
        else:
            # Each turn is tested only against the points it can touch within its look-ahead:
            # - a left turn's circle lies in y >= 0, so its footprint never comes near a point with
            #   y < -radius (rho - |R| >= -y there); right turns are mirrored onto left turns;
            # - a turn that covers at most half its circle within the look-ahead stays in x >= 0;
            # - on a circle of radius |R| no point farther than 2 |R| + radius is ever touched.
            # The 1 mm margin keeps the float32 arithmetic off the cuts, so the result is the same
            # as testing every point against every turn.
            cut = radius + 1e-3
            half_turn = (max_length[curved] if max_length.ndim else max_length) <= np.pi * abs_r
            x, y = x64[:, 0], y64[:, 0]
            ahead = x >= -cut
            first = np.empty(abs_r.shape[0])
            left = radius_c > 0
            for turns, py, on_side in ((left, y32, y >= -cut), (~left, -y32, y <= cut)):
                # py: right turns mirrored onto left turns (exact)
                short = turns & half_turn  # at most half a circle: only the points ahead
                if short.any():
                    near = on_side & ahead
                    first[short] = _first_contact_angle(x32[near], py[near], abs_r[short], r2)
                tight = turns & ~half_turn  # more: only the points within 2 |R| + radius
                if tight.any():
                    near = on_side & (np.hypot(x, y) <= 2.0 * abs_r[tight].max() + cut)
                    first[tight] = _first_contact_angle(x32[near], py[near], abs_r[tight], r2)
        dist[curved] = abs_r * np.maximum(first, 0.0)  # NaN (no contact) becomes inf below
    return np.where(dist <= max_length, dist, np.inf)


def _first_contact_angle(px: Array, py: Array, abs_r: Array, r2: float) -> Array:
    """(C,) angle (rad) turned along each left-turning circle (radius ``abs_r`` (C,) m, centre
    (0, |R|) in the frame of travel) to the first contact with any point, NaN if there is none;
    points px, py (P, 1) or (P, C) float32 m in the frame of travel (one set for every turn, or
    a set a turn), ``r2`` the squared footprint radius. See :func:`arc_collision_distance` for
    the closed form.

    In two passes, the same float32 arithmetic as one numpy expression over the points x turns
    array: :func:`_swept_pairs` (compiled) keeps the (point, turn) pairs within the swept band
    ``| rho - |R| | <= radius`` (the others have no contact angle: NaN), the angles of those only
    are numpy's ``arctan2`` and ``arcsin`` (float32, so the very functions, and the very floats,
    of the whole-array form), and :func:`_turn_minimum` (compiled) takes each turn's smallest."""
    n_turns = abs_r.shape[0]
    if px.shape[0] == 0:
        return np.full(n_turns, np.nan)
    f32 = np.float32  # the stable form is accurate to ~1e-7 of the arc length in float32
    two_r = (2.0 * abs_r).astype(f32)
    turn, neg_xc, neg_px, sin_half = _swept_pairs(px, py, abs_r.astype(f32), two_r, f32(r2))
    # angle in [0, 2 pi), seen from the centre, from the start to the point, in the direction of
    # travel, less the contact's half-angle twice
    psi = np.arctan2(neg_px, neg_xc)
    psi += f32(np.pi)
    half_angle = np.arcsin(sin_half, out=sin_half)
    half_angle *= 2.0
    psi -= half_angle
    return _turn_minimum(psi, turn, n_turns)


@njit(cache=True, nogil=True, error_model="numpy")
def _swept_pairs(px: Array, py: Array, abs_r: Array, two_r: Array,
                 r2: np.float32) -> tuple[Array, Array, Array, Array]:
    """The (point, turn) pairs of :func:`_first_contact_angle` within the swept band: their turn,
    the point's ``-x_c`` and ``-px`` (its coordinates seen from the turn's centre) and the sine of
    the contact's half-angle, ``sqrt(q)``; float32 throughout, each operation as numpy does it on
    the whole array (no fused multiply-add: numba keeps them apart without fastmath)."""
    n_points, n_turns = px.shape[0], abs_r.shape[0]
    per_turn = px.shape[1] > 1  # (P, C): a set of points for every turn
    n = n_points * n_turns
    turn = np.empty(n, np.int64)
    neg_xc = np.empty(n, np.float32)
    neg_px = np.empty(n, np.float32)
    sin_half = np.empty(n, np.float32)
    one = np.float32(1.0)
    four = np.float32(4.0)
    k = 0
    for j in range(n_turns):
        c = j if per_turn else 0
        ar, tr, ar4 = abs_r[j], two_r[j], four * abs_r[j]
        for i in range(n_points):
            x, y = px[i, c], py[i, c]
            px2 = x * x
            p2 = px2 + y * y
            nx = y - ar  # -x_c: the point seen from the centre, along the start's radial direction
            rho = np.sqrt(nx * nx + px2)
            # e = rho - |R| without cancellation: (|p|^2 - 2 |R| py) / (rho + |R|)
            e = (p2 - tr * y) / (rho + ar)
            # q = (radius^2 - e^2) / (4 |R| rho), at most 1: negative (or NaN) off the band
            q = (r2 - e * e) / (rho * ar4)
            if q >= 0:  # (NaN fails this as it fails np.minimum(q, 1) >= 0)
                if q > one:
                    q = one
                turn[k] = j
                neg_xc[k] = nx
                neg_px[k] = -x
                sin_half[k] = np.sqrt(q)
                k += 1
    return turn[:k], neg_xc[:k], neg_px[:k], sin_half[:k]


@njit(cache=True, nogil=True, error_model="numpy")
def _turn_minimum(psi: Array, turn: Array, n_turns: int) -> Array:
    """(C,) the smallest ``psi`` of each turn (float64), NaN for a turn with none."""
    out = np.full(n_turns, np.inf)
    seen = np.zeros(n_turns, np.bool_)
    for k in range(psi.shape[0]):
        v = psi[k]
        if v == v:  # NaN skipped, as np.fmin does
            j = turn[k]
            seen[j] = True
            if v < out[j]:
                out[j] = v
    for j in range(n_turns):
        if not seen[j]:
            out[j] = np.nan
    return out


def _pose_parts(samples: Array, tau: Array) -> tuple[Array, Array, Array]:
    samples = np.asarray(samples, dtype=float).reshape(-1, 3)
    tau = np.asarray(tau, dtype=float)
    shape = (-1,) + (1,) * max(tau.ndim - 1, 0)
    vx, vy, w = (samples[:, i].reshape(shape) for i in range(3))
    return twist_motion(vx, vy, w, tau)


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
    speed = np.hypot(vx, vy) if vy.any() else np.abs(vx)  # hypot(vx, 0) = |vx| exactly
    moving = speed > 0
    abs_w = np.abs(w)
    direction = np.where(moving, np.arctan2(vy, vx), 0.0)
    look = params.look_ahead(limits)
    dist = arc_collision_distance(speed, w, direction, points, params.radius, look)
    d = np.minimum(dist, look)
    with np.errstate(divide="ignore", invalid="ignore"):
        arc_angle = np.where(moving, d * abs_w / np.where(moving, speed, 1.0), np.inf)
    t_r = dt + params.brake_delay if params.hold_period else 0.0  # s before braking starts
    tol = 1e-12
    admissible = (speed * t_r + speed * speed / (2.0 * limits.max_accel) <= d + tol) & (
        abs_w * t_r + w * w / (2.0 * limits.max_alpha) <= arc_angle + tol)
    if params.heading_at == "brake":
        t_brake = np.maximum(speed / limits.max_accel, abs_w / limits.max_alpha)
        tau = dt + 0.5 * t_brake  # constant velocity for dt, then braking along the same circle
    else:
        tau = np.full(speed.shape, params.predict_time)
    x, y, turned = _pose_parts(samples, tau)
    g = np.asarray(goal_robot, dtype=float).reshape(2)
    motion = turned + direction  # heading of travel at the predicted pose
    theta = np.arctan2(g[1] - y, g[0] - x) - motion
    theta += np.pi  # wrapped to [-pi, pi): (theta + pi) % (2 pi) - pi, with % as np.remainder
    theta = np.fmod(theta, 2.0 * np.pi, out=theta)  # computes it for a positive divisor
    theta += np.where(theta < 0, 2.0 * np.pi, 0.0)
    theta -= np.pi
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


@lru_cache(maxsize=16)
def _blur_matrix(n: int, sigma: float) -> Array:
    """(n, n) read-only matrix of the 1-D Gaussian blur (std ``sigma`` cells, truncated at 4 sigma
    as scipy) with zero padding over ``n`` cells; depends on the parameters only, so cached."""
    radius = int(4.0 * sigma + 0.5)
    i = np.arange(n)
    d = i[:, None] - i[None, :]
    kernel = np.exp(-0.5 * (d / sigma) ** 2) * (np.abs(d) <= radius)
    kernel.setflags(write=False)
    return kernel


def _blur(a: Array, sigma: float, first_axis: int = 0) -> Array:
    """Separable Gaussian blur (std ``sigma`` cells, truncated at 4 sigma as scipy) with zero
    padding, along every axis from ``first_axis`` on that is longer than 1 (one small matrix
    product per axis, as ``np.tensordot`` does it)."""
    for axis in range(first_axis, a.ndim):
        n = a.shape[axis]
        if n == 1:
            continue
        order = (axis, *(i for i in range(a.ndim) if i != axis))  # np.moveaxis(a, axis, 0)
        moved = a.transpose(order)
        blurred = np.dot(_blur_matrix(n, sigma), moved.reshape(n, -1)).reshape(moved.shape)
        a = blurred.transpose([order.index(i) for i in range(a.ndim)])  # and back
    return a


def smooth(values: Array, mask: Array, shape: tuple[int, ...], sigma: float) -> Array:
    """Fox's sigma: Gaussian smoothing (std ``sigma`` grid cells) of ``values`` over the samples in
    ``mask`` only (normalised convolution over the velocity grid ``shape``); NaN outside the mask."""
    both = np.empty((2, mask.size))  # the masked values and the mask, blurred together
    np.copyto(both[0], np.where(mask, values, 0.0))
    np.copyto(both[1], mask)
    if sigma > 0:
        both = _blur(both.reshape((2,) + tuple(shape)), sigma, first_axis=1).reshape(2, -1)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = both[0] / both[1]
    else:
        out = both[0]
    return np.where(mask, out, np.nan)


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
    in_vs = terms.velocity <= limits.max_speed + 1e-9  # velocity = |(vx, vy)|
    reachable = in_vs & terms.admissible
    norm = np.empty((samples.shape[0], 3))
    for i, term in enumerate((terms.heading, terms.clearance, terms.velocity)):
        norm[:, i] = normalise(term, reachable, params.normalise)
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
        # np.nanargmax without its overhead: the first maximum over V_r (smoothed is NaN elsewhere)
        chosen, braking = int(np.argmax(np.where(reachable, smoothed, -np.inf))), False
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
        scan = scan.for_planning()  # unusable lines: no freer than their neighbours (omnilab.scan)
        command, debug = dwa_plan(scan, goal_robot, velocity_robot, dt, self.params, self.limits)
        return PlanResult(command=command, debug=debug)
