"""Our stages after the paper's IDWA: rules for speed and safety, each with its own parameter set
(:mod:`omnilab.planning.idwa.params`), each off by default, each switched on by its parameters.
With all of them off the planner is the paper's form (``omnilab/data/methods/spa_paper.yaml``).
:func:`omnilab.planning.idwa.planner.idwa_plan` runs them in the order below.

**Braking** (:class:`~.params.Braking`, ``rule: braking``). The distances that matter for
safety follow the braking distance at speed v, with a deceleration ``a = brake_fraction *
max_accel`` and a reaction time of one control period plus ``latency``::

    b(v) = v t_r + v^2 / (2 a),   t_r = dt + latency

the slowing distance d_s becomes ``slow_distance + b(v_cruise)``, window II reaches
``near_distance + b(|v_now|)`` (:func:`braking_distances`), and the speed never exceeds what
stops the robot before ``stop_distance`` from what is ahead (:func:`braking_speed` of
``ahead - stop_distance``).

**Path speed** (:class:`~.params.PathSpeed`, ``rule: free_run``; ``zones`` is the slow zone
above, off). The slow zone counts whatever lies within +-``ahead_half_angle`` of the heading,
also the box the heading was deflected to pass beside, and slows over fixed distances. The free
run instead is how far the square body (half-side r, faces along the robot frame's axes) moves
along the heading before a scan point enters it, grown by ``margin`` (:func:`free_run`), and the
speed is the braking speed of that run less ``stop_gap``, at least ``min_speed``::

    v = max(min_speed, min(v_cruise, a (sqrt(t_r^2 + 2 (f - stop_gap) / a) - t_r)))

so the robot drives at speed past what is beside its path and brakes only for what is on it
(the braking stage's cone cap and its longer d_s are then not used; window II's reach is). With
``along: both`` the run is the shorter of those along the heading and along the current
velocity (the way the body goes while the velocity turns). A negative ``margin`` narrows the
band: grazes at the body's edge, which the windows' clearance and the face guard see to, do not
brake. The deceleration counted on is the braking stage's ``brake_fraction * max_accel``: the
simulated base trails its commands (SPA's velocity window starts from the measured velocity unless
``window_origin: commanded``), so
it brakes at about 1.4 m/s^2 of its 2.5, and about one half is what this rule may count on.

**Speed drops** (:class:`~.params.SpeedDrops`). With ``turn_time`` > 0 the speed drops before a
sharp heading change: turning the velocity by ``delta`` takes a velocity change of
``2 v sin(delta / 2)``, reached at ``a`` within ``turn_time`` only for
``v <= a turn_time / (2 sin(delta / 2))`` (:func:`turn_speed`). With ``goal_slowdown`` the speed
stays within :func:`braking_speed` of the goal distance: the robot slows for the destination
and stops at it.

**Widening hysteresis** (:class:`~.params.Widening`; ``widen_after`` = ``narrow_after`` = 1 is
the paper's rule, that widens and turns back at once). Window I widens only after its sector
has had no wide enough area for ``widen_after`` frames in a row (until then its heading is the
target direction and window II finds the way); once widened, it turns back to its own sector
only after that sector has had an area for ``narrow_after`` frames in a row
(:func:`widening_flags`, :func:`widening_next`).

**Face guard** (:class:`~.params.FaceGuard`, ``time`` tau > 0). The decided velocity (Eq. 9's)
closes on no scan point faster than the point's gap to the square body over tau
(:func:`guard_velocity`): beside a face the velocity slides along it instead of pushing the face
into the box, whatever heading window II chose. (When both edges of window II's area bind, its
heading is the middle of the crossed bounds, and that heading often has a component towards a
box a few centimetres beside the body: the contacts at 0.5-1 m/s.)

**Alignment** (:class:`~.params.Alignment`, ``gain`` k > 0; the paper's base translates
without turning). The square body sweeps a band 2 r (|cos theta| + |sin theta|) wide when it
moves at ``theta`` from its front: 2 r face on, 2 sqrt(2) r along a diagonal. The body turns
towards the nearest attitude that puts one of its four faces square to the heading:
``omega = omega_0 + k e``, ``e = theta - (pi/2) round(theta / (pi/2))`` in [-pi/4, pi/4], within
``max_alpha * dt`` of the current yaw rate (:func:`align_omega`). The headings the windows
remember (the hysteresis) are turned back by the yaw since the last step.

(The crossed rule, :class:`~.params.Crossed`, is ours too but acts inside Eq. 14's geometry:
:func:`omnilab.planning.idwa.areas.crossed_heading`.)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from omnilab.geometry import polar_to_cartesian
from omnilab.planning.idwa.params import Braking, Widening
from omnilab.scan import line_directions

Array = NDArray[np.float64]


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


def free_run(d: Array, angles: Array, heading: float, r: float, margin: float) -> float:
    """m, how far the square body (half-side ``r`` m, faces along the robot frame's axes) moves
    along ``heading`` (rad) before a scan point (distances ``d`` (M,) m at ``angles`` (M,) rad)
    enters the body grown by ``margin`` m (inf: none does).

    Per axis c of the grown square (half-side R = r + margin), the point p meets it at the times
    t with ``|p_c - t u_c| <= R`` (u the heading's unit vector): the slab
    ``[(p_c - R) / u_c, (p_c + R) / u_c]``, all t when u_c = 0 and |p_c| <= R, none when
    |p_c| > R. The point enters at the later of the two slabs' starts, if that is before the
    earlier end. A point already within the grown square counts (at 0) only when it lies ahead
    of the body's front extent ``p . u >= r (|u_x| + |u_y|)``; one beside the body, within the
    margin, is passed, not hit."""
    d = np.asarray(d, dtype=float)
    ok = np.isfinite(d)
    if not ok.any():
        return math.inf
    p = polar_to_cartesian(d[ok], np.asarray(angles, dtype=float)[ok])
    u = np.array([math.cos(heading), math.sin(heading)])
    big = r + margin
    lo, hi = np.full(len(p), -np.inf), np.full(len(p), np.inf)
    for c in (0, 1):
        if abs(u[c]) > 1e-12:
            a, b = (p[:, c] - big) / u[c], (p[:, c] + big) / u[c]
            lo, hi = np.maximum(lo, np.minimum(a, b)), np.minimum(hi, np.maximum(a, b))
        else:
            out = np.abs(p[:, c]) > big
            lo, hi = np.where(out, np.inf, lo), np.where(out, -np.inf, hi)
    ahead = p @ u >= r * (abs(u[0]) + abs(u[1]))
    hit = (lo <= hi) & (hi >= 0.0) & ((lo >= 0.0) | ahead)
    return float(np.max([np.min(lo[hit]), 0.0])) if hit.any() else math.inf


def turn_speed(delta: float, decel: float, turn_time: float) -> float:
    """m/s, the largest speed whose velocity turns by ``delta`` rad within ``turn_time`` s at
    ``decel`` m/s^2: the change ``2 v sin(delta / 2)`` must be at most ``decel turn_time``."""
    chord = 2.0 * abs(math.sin(0.5 * delta))
    return math.inf if chord == 0.0 else decel * turn_time / chord


def braking_distances(p: Braking, slow_distance: float, near_distance: float, far_distance: float,
                      cruise: float, v_now: float, decel: float, reaction: float) -> tuple[float, float]:
    """The braking stage's d_s and window II's distance (m): ``slow_distance + b(cruise)`` and
    ``near_distance + b(v_now)`` (at most ``far_distance``); unchanged when it is off."""
    if p.rule != "braking":
        return slow_distance, near_distance
    return (slow_distance + braking_distance(cruise, decel, reaction),
            min(far_distance, near_distance + braking_distance(v_now, decel, reaction)))


def widening_flags(p: Widening, wide: bool, frames: int) -> tuple[bool, bool]:
    """(may_widen, keep_wide) of window I this frame, from the state: widened or not, and the
    frames in a row so far (narrow: without an area; widened: with one)."""
    if wide:  # turn back once the sector has had an area narrow_after frames in a row
        return True, frames + 1 < p.narrow_after
    return frames + 1 >= p.widen_after, False  # widen once it has had none widen_after frames in a row


def widening_next(wide: bool, frames: int, widened: bool, narrow_found: bool) -> tuple[bool, int]:
    """The state after a frame in which window I ``widened`` (or not) and its own sector had an
    area (``narrow_found``)."""
    if widened:
        return True, (frames + 1 if narrow_found else 0) if wide else 0
    return False, 0 if (narrow_found or wide) else frames + 1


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
    body (g = 0) and unmeasured lines do not count.

    Only points with ``g < |v| time`` can bind, and a point's gap is at least its larger
    coordinate less r, ``max(|x|, |y|) - r = d max(|cos|, |sin|) - r`` (the same float as the
    larger of the two offsets that make g), so only the lines where that is below ``|v| time``
    are looked at (:func:`omnilab.scan.line_directions`: the lines' cosines and sines)."""
    v = np.asarray(v, dtype=float).copy()
    d = np.asarray(d, dtype=float)
    reach = (math.hypot(v[0], v[1]) + 1e-9) * time  # m, the gaps that can bind are below this
    c, s = line_directions(angles)
    near = d * np.maximum(np.abs(c), np.abs(s)) - r < reach  # (unmeasured lines, inf or NaN, are not)
    if not near.any():
        return v
    x, y = polar_to_cartesian(d[near], np.asarray(angles)[near]).T
    ox, oy = np.sign(x) * np.maximum(np.abs(x) - r, 0.0), np.sign(y) * np.maximum(np.abs(y) - r, 0.0)
    g = np.hypot(ox, oy)
    keep = (g > 0.0) & (g < reach)  # only these can bind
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


def align_omega(omega: float, heading: float, gain: float, omega_now: float, max_step: float | None) -> float:
    """rad/s, the alignment stage: ``omega + gain e`` with ``e`` the heading's angle (rad) from the
    nearest face's axis, within ``max_step`` rad/s of ``omega_now`` (None: no window)."""
    quarter = 0.5 * math.pi
    omega += gain * (heading - quarter * round(heading / quarter))
    if max_step is not None:
        omega = min(max(omega, omega_now - max_step), omega_now + max_step)
    return omega
