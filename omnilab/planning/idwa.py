"""The paper's improved dynamic window approach (IDWA) for the omnidirectional base (section 3).

The omnidirectional platform moves in any direction without turning, so the decision is only a
direction ``theta`` and a speed ``v`` (Fig. 16), converted to the robot frame by Eq. (9) in our
convention (x forward, y left, counter-clockwise positive)::

    vx = |v| cos(theta),   vy = |v| sin(theta)

(the paper writes y = |v| cos(theta) with its own axes; the rotation ``omega`` stays at zero unless
:attr:`IDWAParams.omega` or :attr:`IDWAParams.align_gain` asks for one).

One control period, as the paper builds it:

1. **Free areas** (Fig. 17). Against a window's distance each scan line is *blocked* (an obstacle,
   or a red boundary line, nearer than the distance) or *free*. Short runs are merged: blocked
   runs shorter than ``min_blocked_run`` lines become free (the mirror's support struts make such
   runs) and free runs shorter than ``min_free_run`` lines (the team's 4) become blocked. Each run
   of free lines, taken round the whole circle, is a free area, bounded on its right (clockwise)
   and left (counter-clockwise) by the scan lines of two obstacles.
2. **Width** of a free area (Fig. 18, Eqs. 10-11): the shortest chord between the scan-line points
   of the two bounding obstacles, over all i*j pairs of their lines (law of cosines)::

       D_k = sqrt(R_i^2 + L_j^2 - 2 R_i L_j cos(theta_k)),   W = min_k D_k

   An area narrower than the robot (``2 r + width_margin``) is refused. Up to ``chord_lines`` lines
   of each obstacle, those nearest the gap, enter the i*j pairs; an area spanning more than 180
   degrees is never narrow (its chord goes behind the robot).
3. **Heading in an area** (Fig. 19, Eqs. 12-14). ``theta_V`` points at the target (Eq. 13, signed
   here: the angle of T from the front, CCW positive). For each line of a bounding obstacle at
   direction ``X`` and distance ``D_R`` the robot's half-width ``r`` clears it when
   ``r <= D_R tan(theta_R)``, ``theta_R = |theta_V - X|`` (Eq. 14, second case:
   ``theta_Vnew = theta_V``); otherwise the heading is deflected to
   ``theta_Vnew = X -+ atan(|r / D_R|)`` (Eq. 14, first case). *Our reading of "X"*: the direction
   of the obstacle's scan line that binds (the one closest to the target, Eq. 12's ``theta_min``);
   the sign turns the heading away from that obstacle, into the gap ("-" for an obstacle on the
   left, "+" on the right). Taking every line of both bounding obstacles gives the admissible
   heading interval ``[lo, hi]``; ``theta_Vnew`` is ``theta_V`` clipped into it, which is Eq. 14's
   case split line by line (``heading_rule="paper"``, ``deflection="atan"``, the defaults).
   Options: ``deflection="asin"``, the team's narrowing of each edge by ``asin(r / d)`` (exact for
   a round robot), ``deflection="square"``, the exact cone of directions in which the square body
   (half-side r, not turning) would touch the point (what data/methods/spa.yaml uses: Eq. 14's
   atan lets the corners pass too close); ``heading_rule="team"``: the heading is the middle of
   the narrowed edges instead of the target clipped into them. ``r`` is
   ``robot_half_width + clearance``. When the two edges leave no admissible heading although
   Eq. 11's chord is wide enough, the heading is the middle of the two bounds.
4. **Two dynamic windows** (Figs. 20-21). Window I looks far (``far_distance``, 2.5 m) over
   +-``far_half_sector`` (60 degrees) around the target direction and chooses the area whose
   heading deviates least from the target (Fig. 17's priority: "the area closer to the target
   point takes precedence"); if no area there is wide enough it widens to +-``far_wide_half_sector``
   (120 degrees). Window II looks near (``near_distance``, 0.85 m) over +-``near_half_sector``
   (75 degrees) around window I's heading, takes that heading as its target, and chooses the
   final area and heading. Both windows keep hysteresis: the area holding the previous frame's
   heading is kept unless another one beats it by more than ``hysteresis`` (rad).
   The team's choice rule (``choice_rule="team"``): the widest area, the one nearer the previous
   heading when two differ by less than ``hysteresis`` / line spacing lines.
   Our additions, documented here: the windows' distances are capped at the goal distance plus
   r (an obstacle behind the target does not block the way to it); when window II finds no wide
   enough area the widest free area of the whole circle is taken (``fallback``); the robot stops
   rather than drive at a line blocked within ``slow_distance`` (d_s).
5. **Speed and the dynamic window in velocity space**: the configured speed (the paper's
   0.25 m/s), slowed down linearly to ``min_speed`` when the nearest thing within
   +-``ahead_half_angle`` of the heading is nearer than ``slow_distance``; then, from the current
   velocity, only a (vx, vy) reachable within ``max_accel * dt`` in one control period (the
   paper's V_d) is commanded.
6. **Rotation** (ours, off by default: the paper's base translates without turning). The square
   body sweeps a band 2 r (|cos theta| + |sin theta|) wide when it moves at ``theta`` from its
   front: 2 r face on, 2 sqrt(2) r along a diagonal. With ``align_gain`` k > 0 the body turns
   towards the nearest attitude that puts one of its four faces square to the heading:
   ``omega = omega_0 + k e``, ``e = theta - (pi/2) round(theta / (pi/2))`` in [-pi/4, pi/4],
   within ``max_alpha * dt`` of the current yaw rate and within ``max_omega``. The headings the
   windows remember (the hysteresis) are turned back by the yaw since the last step.

The per-step geometry (runs of both windows, the areas' bounding lines, cones, bounds and chords,
the ahead cone) runs in compiled kernels (:mod:`omnilab.planning.kernels`) that do exactly the
floating-point operations of the array expressions they replaced (bit-identical results), and so
do the looks of both windows (the areas meeting each sector, their headings and costs, the choice
with its hysteresis, the widened look and the fallback: :func:`plan_windows`, one kernel a step);
Python builds the debug records from the kernels' arrays. The same looks in Python
(:func:`plan_windows_reference`: :func:`run_window`, :func:`free_areas`, :func:`choose_area`)
and :func:`free_areas_reference`, the straightforward area-by-area numpy form, are kept for the
tests. Scans must have evenly spaced lines (:func:`omnilab.scan.line_angles`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from omnilab.params import (
    Params,
    ParamsError,
    check_count,
    check_nonnegative,
    check_positive,
    check_range,
)
from omnilab.planning.base import Command, PlanResult, VelocityLimits, make_record
from omnilab.planning.kernels import (
    AREA_ROW,
    LOOKS_HEADER,
    ahead_nearest,
    area_todo,
    bounds_and_chords,
    cone_edges,
    gather_lines,
    gather_square_lines,
    merged_runs,
    square_bounds_and_chords,
    square_gather,
    square_looks,
    window_looks,
)
from omnilab.scan import Scan

Array = NDArray[np.float64]
TWO_PI = 2.0 * math.pi
_NO_ROWS = np.empty((0, 11))  # no bounded area: the (0, 11) rows of window_looks' f
_NO_ROWS.setflags(write=False)


@dataclass(frozen=True)
class IDWAParams(Params):
    """Parameters of the improved DWA (defaults: the paper and the team's distances)."""

    speed: float = 0.25  # m/s, configured travel speed (the paper's trials)
    min_speed: float = 0.08  # m/s, creep speed when something is close ahead
    slow_distance: float = 0.6  # m, start slowing when the way ahead is nearer than this (d_s)
    stop_distance: float = 0.3  # m, creep speed at or below this distance ahead
    ahead_half_angle: float = 0.5236  # rad (30 deg), cone around the heading that counts as ahead
    robot_half_width: float = 0.225  # m, r of Eq. 14 (the 0.45 m robot; the team used 0.20)
    width_margin: float = 0.05  # m, a free area must be at least 2 r + margin wide
    clearance: float = 0.10  # m, added to r in Eq. 14 (a square robot's corners reach 0.32 m)
    far_distance: float = 2.5  # m, dynamic window I (the team's "far")
    far_half_sector: float = 1.0472  # rad (60 deg), window I around the target direction
    far_wide_half_sector: float = 2.0944  # rad (120 deg), window I widened when nothing fits
    near_distance: float = 0.85  # m, dynamic window II (the team's "half-close", 80-90 cm)
    near_half_sector: float = 1.309  # rad (75 deg), window II around window I's heading
    min_free_run: int = 4  # lines, free runs shorter than this are merged into blocked
    min_blocked_run: int = 2  # lines, blocked runs shorter than this are merged into free (struts)
    chord_lines: int = 15  # lines of each bounding obstacle (nearest the gap) used in Eq. 11
    hysteresis: float = 0.2094  # rad (4 lines), margin by which a new area must beat the last one
    heading_rule: Literal["paper", "team"] = "paper"  # Eq. 14: target clipped into the area | team: middle
    deflection: Literal["atan", "asin", "square"] = "atan"  # Eq. 14 atan(r/D_R) | team asin(r/d) | square body
    choice_rule: Literal["paper", "team"] = "paper"  # closest to the target (Fig. 17) | widest (team)
    boundary_as_obstacle: bool = True  # red boundary lines block scan lines like obstacles
    goal_tolerance: float = 0.05  # m, stop when the goal is this close
    accel_window: bool = True  # keep the command within max_accel * dt of the current velocity
    omega: float = 0.0  # rad/s, rotation asked for (0: the paper's pure translation)
    align_gain: float = 0.0  # 1/s, turn the body to put a face square to the heading (0: never; ours)

    def __post_init__(self) -> None:
        for name in ("speed", "slow_distance", "robot_half_width", "far_distance", "near_distance",
                     "ahead_half_angle"):
            check_positive(name, getattr(self, name))
        for name in ("min_speed", "stop_distance", "width_margin", "clearance", "hysteresis", "goal_tolerance",
                     "align_gain"):
            check_nonnegative(name, getattr(self, name))
        for name in ("far_half_sector", "far_wide_half_sector", "near_half_sector"):
            check_range(name, getattr(self, name), 1e-3, math.pi)
        check_range("omega", self.omega, -10.0, 10.0)
        if self.min_speed > self.speed:
            raise ParamsError(f"min_speed must be <= speed, got {self.min_speed} > {self.speed}")
        if self.stop_distance >= self.slow_distance:
            raise ParamsError("stop_distance must be < slow_distance")
        if self.near_distance > self.far_distance:
            raise ParamsError("near_distance (window II) must be <= far_distance (window I)")
        if self.far_wide_half_sector < self.far_half_sector:
            raise ParamsError("far_wide_half_sector must be >= far_half_sector")
        for name in ("min_free_run", "min_blocked_run", "chord_lines"):
            check_count(name, getattr(self, name))
        if self.heading_rule not in ("paper", "team"):
            raise ParamsError(f"heading_rule must be 'paper' or 'team', got {self.heading_rule!r}")
        if self.deflection not in ("atan", "asin", "square"):
            raise ParamsError(f"deflection must be 'atan', 'asin' or 'square', got {self.deflection!r}")
        if self.choice_rule not in ("paper", "team"):
            raise ParamsError(f"choice_rule must be 'paper' or 'team', got {self.choice_rule!r}")

    @property
    def required_width(self) -> float:
        """m, the narrowest free area the robot is sent through: 2 r + margin."""
        return 2.0 * self.robot_half_width + self.width_margin


# ----------------------------------------------------------------------------- pure functions


def omni_velocity(theta: float, v: float) -> Array:
    """Eq. (9) in the robot frame: direction ``theta`` (rad, CCW from the front) and speed ``v``
    (m/s) to (vx, vy) (2,) m/s."""
    return np.array([v * math.cos(theta), v * math.sin(theta)])


def effective_ranges(scan: Scan, boundary_as_obstacle: bool = True) -> Array:
    """(N,) m: distance to the first thing to avoid along each line (obstacle, or boundary line)."""
    if boundary_as_obstacle:
        return np.minimum(scan.ranges, scan.boundary)
    return np.asarray(scan.ranges)


Runs = tuple[list[int], list[int], list[bool]]  # (starts, lengths, values) of circular runs


def circular_runs(mask: NDArray[np.bool_]) -> Runs:
    """Runs of equal values of a circular (N,) mask: (starts, lengths, values) as lists, in index
    order (neighbours in the lists are neighbours on the circle). One value: one run (0, N)."""
    n = mask.shape[0]
    change = np.empty(n, dtype=bool)
    change[0] = mask[0] != mask[-1]
    np.not_equal(mask[1:], mask[:-1], out=change[1:])
    idx = np.flatnonzero(change)
    if idx.size == 0:
        return [0], [n], [bool(mask[0])]
    starts = idx.tolist()
    lengths = [b - a for a, b in zip(starts, starts[1:])] + [starts[0] + n - starts[-1]]
    return starts, lengths, mask[idx].tolist()


def _flip_short(runs: Runs, n: int, value: bool, min_len: int) -> Runs:
    """Runs of ``value`` shorter than ``min_len`` take their neighbours' value; equal neighbours
    are joined (circularly)."""
    starts, lengths, values = runs
    if len(starts) < 2:
        return runs
    vals = [(not v) if (v == value and ln < min_len) else v for v, ln in zip(values, lengths)]
    if vals == values:
        return runs
    out_s: list[int] = []
    out_l: list[int] = []
    out_v: list[bool] = []
    for st, ln, v in zip(starts, lengths, vals):
        if out_v and out_v[-1] == v:
            out_l[-1] += ln
        else:
            out_s.append(st)
            out_l.append(ln)
            out_v.append(v)
    if len(out_v) > 1 and out_v[0] == out_v[-1]:
        out_s[0] = out_s.pop()
        out_l[0] += out_l.pop()
        out_v.pop()
    if len(out_v) == 1:
        return [0], [n], out_v
    return out_s, out_l, out_v


def merge_runs(runs: Runs, n: int, min_free_run: int, min_blocked_run: int) -> Runs:
    """Merge short runs into their neighbours: first blocked runs shorter than
    ``min_blocked_run`` become free (the mirror's struts, single-line noise), then free runs
    shorter than ``min_free_run`` become blocked (too narrow to be a way through; the team's 4)."""
    return _flip_short(_flip_short(runs, n, True, min_blocked_run), n, False, min_free_run)


def runs_mask(runs: Runs, n: int) -> NDArray[np.bool_]:
    """(N,) the circular mask the runs describe."""
    starts, lengths, values = runs
    rep = np.repeat(np.array(values, dtype=bool), lengths)
    s0 = starts[0]
    return np.concatenate([rep[n - s0:], rep[:n - s0]]) if s0 else rep


def merge_short_runs(blocked: NDArray[np.bool_], min_free_run: int, min_blocked_run: int) -> NDArray[np.bool_]:
    """(N,) a circular blocked mask with its short runs merged (:func:`merge_runs`)."""
    n = blocked.shape[0]
    return runs_mask(merge_runs(circular_runs(blocked), n, min_free_run, min_blocked_run), n)


def classify_lines(d: Array, distance: float, min_free_run: int = 4, min_blocked_run: int = 2) -> NDArray[np.bool_]:
    """(N,) bool: a line is blocked when something lies nearer than ``distance`` (m) along it,
    after :func:`merge_short_runs`."""
    return merge_short_runs(d < distance, min_free_run, min_blocked_run)


def chord_width(r_right: Array, a_right: Array, r_left: Array, a_left: Array) -> tuple[float, int, int]:
    """Eqs. (10)-(11): the shortest distance (m) between the scan-line points of two obstacles.

    ``r_right`` (I,) m at angles ``a_right`` (I,) rad, ``r_left`` (J,) m at ``a_left`` (J,) rad;
    all i*j pairs ``D = sqrt(R_i^2 + L_j^2 - 2 R_i L_j cos(theta_k))`` with ``theta_k`` the angle
    between the two lines. Returns (W, i, j) with the indices of the pair that gives it.
    """
    cos_t = np.cos(a_left[None, :] - a_right[:, None])
    d2 = r_right[:, None] ** 2 + r_left[None, :] ** 2 - 2.0 * r_right[:, None] * r_left[None, :] * cos_t
    k = int(np.argmin(d2))
    i, j = divmod(k, r_left.shape[0])
    return math.sqrt(max(float(d2[i, j]), 0.0)), i, j


@dataclass(frozen=True, eq=False)
class FreeArea:
    """One free area (Fig. 17) in one window; angles in the robot frame (rad)."""

    start: int  # index of its first (most clockwise) free line
    n_lines: int  # number of free lines
    first_angle: float  # rad, angle of the first free line
    last_angle: float  # rad, angle of the last (most counter-clockwise) free line
    width: float  # m, Eq. 11's shortest chord between the bounding obstacles (inf: unbounded)
    chord: Array  # (2, 2) m, the two scan-line points that give the width (NaN when unbounded)
    lo: float  # rad, most clockwise admissible heading (right obstacle cleared), in the window
    hi: float  # rad, most counter-clockwise admissible heading (left obstacle cleared)
    heading: float  # rad, theta_Vnew in this area (Eq. 14)
    cost: float  # rad, |heading - window target|: Fig. 17's priority (smaller is better)
    wide_enough: bool  # width >= 2 r + margin and lo <= hi
    bind_angle: float  # rad, X: the obstacle line that binds the heading (Eq. 12's theta_min)
    bind_distance: float  # m, D_R of that line (inf when none)
    deflected: bool  # Eq. 14 first case: theta_V did not clear and was deflected


@dataclass(frozen=True, eq=False)
class WindowResult:
    """Debug record of one dynamic window."""

    name: str  # "I" or "II"
    center: float  # rad, robot frame: the sector's centre (target direction / window I heading)
    half_sector: float  # rad
    distance: float  # m, lines blocked nearer than this
    target: float  # rad, the direction this window aims for
    blocked: NDArray[np.bool_]  # (N,) after merging short runs
    areas: tuple[FreeArea, ...]  # every free area seen in the sector
    chosen: int  # index into areas, -1 when none is wide enough
    heading: float  # rad, this window's heading (the target when nothing was chosen)
    widened: bool = False  # window I had to widen its sector


def deflection_angles(d: Array, angle: Array, r: float, rule: str, side: int) -> Array | tuple[Array, Array]:
    """(…) rad: how far a heading must stay from each obstacle line to clear it (Eq. 14).

    ``d`` m and ``angle`` rad the lines' points (any shape), ``r`` m the robot's half-width (plus
    clearance). ``rule``: ``"atan"`` the paper's ``atan(|r / D_R|)``; ``"asin"`` the team's
    ``asin(r / d)`` (exact for a round robot of radius r: the path passes at lateral distance r);
    ``"square"`` exact for the square body of half-side r that translates without turning (the
    robot frame is the body's): the heading must avoid the cone of directions from the body's
    corners to the point. ``side`` +1 for an obstacle counter-clockwise of the gap (the returned
    angle is subtracted from the line angle), -1 for one clockwise of it (added), 0 for both
    (a pair: (clockwise, counter-clockwise)). All results lie in [0, pi/2].
    """
    if rule == "atan":
        out = np.arctan(r / d)
        return (out, out) if side == 0 else out
    if rule == "asin":
        out = np.arcsin(np.minimum(r / d, 1.0))
        return (out, out) if side == 0 else out
    c, s = np.cos(angle), np.sin(angle)
    if np.shape(d) != c.shape:
        d, c, s = np.broadcast_arrays(d, c, s)
    cw, ccw = _square_cones(d, _square_terms(c, s, r), r)
    if side == 0:
        return cw, ccw
    return ccw if side > 0 else cw


def _square_terms(c: Array, s: Array, r: float) -> Array:
    """(9, ...) the distance-free terms of the square rule for lines of direction (c, s): the
    four corners' numerators, their offsets to the line distance, and max(|c|, |s|).

    The angle, seen from the line direction u = (cos a, sin a), of p - q for each body corner
    q = r (sx, sy) is atan2(cross(u, p - q), dot(u, p - q)), with dot = d - u.q and
    cross = -(cross(u, q)) because p is along u. P = r (c + s), M = r (c - s)."""
    big_p, big_m = r * (c + s), r * (c - s)
    return np.array([-big_m, -big_p, big_m, big_p, -big_p, big_m, big_p, -big_m, np.maximum(np.abs(c), np.abs(s))])


def _square_cones(d: Array, terms: Array, r: float) -> tuple[Array, Array]:
    """The square rule's (clockwise, counter-clockwise) clearance angles of points at distance
    ``d`` (m, >= 0) along lines with :func:`_square_terms` ``terms``: the four corners at once
    (one arctan2 over (4, ...)); a point within the body (+ clearance) gets pi/2. The clipping
    and the floor are :func:`omnilab.planning.kernels.cone_edges` (shared with
    :func:`area_bounds`)."""
    rel = np.arctan2(terms[:4], d + terms[4:8])
    shape = rel.shape[1:]
    cw, ccw = cone_edges(np.ascontiguousarray(rel.reshape(4, -1)), np.ascontiguousarray(d, dtype=float).reshape(-1),
                         np.ascontiguousarray(terms[8], dtype=float).reshape(-1), float(r))
    return cw.reshape(shape), ccw.reshape(shape)


@functools.lru_cache(maxsize=16)
def _square_table(n: int, angle0: float, res: float, r: float, k_max: int) -> Array:
    """(9, N, N + 2 k_max + 1) :func:`_square_terms` of the line ``o`` lines from an area's first
    line ``s``, at angle ``o res + (angle0 + s res)`` (o from -k_max to N + k_max, column
    ``o + k_max``): the same angles :func:`area_bounds` would compute, once per scan geometry."""
    offset = np.arange(-k_max, n + k_max + 1)[None, :]
    angle = offset * res + (angle0 + np.arange(n)[:, None] * res)
    table = _square_terms(np.cos(angle), np.sin(angle), r)
    table.setflags(write=False)
    return table


def _wrap(a: float) -> float:
    return (a + math.pi) % TWO_PI - math.pi


def _area_record(s: int, length: int, a_s: float, t_rel: float, c_rel: float, half_sector: float,
                 lo: float, hi: float, width: float, chord: Array, bind_lo: tuple[float, float] | None,
                 bind_hi: tuple[float, float] | None, res: float, p: IDWAParams) -> FreeArea:
    """Heading (Eq. 14 clipped into the window), cost and record of one area (angles relative to
    its first line ``a_s``)."""
    lo_w, hi_w = max(lo, c_rel - half_sector), min(hi, c_rel + half_sector)
    feasible = lo_w <= hi_w
    if p.heading_rule == "team" and not (math.isinf(lo) or math.isinf(hi)):
        h_rel = 0.5 * (lo_w + hi_w) if feasible else 0.5 * (lo + hi)
    else:
        h_rel = min(max(t_rel, lo_w), hi_w) if feasible else 0.5 * (lo + hi)
    deflected = False
    bind_angle, bind_distance = math.nan, math.inf
    if bind_lo is not None and bind_hi is not None:
        if feasible and t_rel > hi_w and hi_w == hi:  # Eq. 14, first case, left obstacle
            deflected, (bind_angle, bind_distance) = True, bind_hi
        elif feasible and t_rel < lo_w and lo_w == lo:  # first case, right obstacle
            deflected, (bind_angle, bind_distance) = True, bind_lo
        else:  # second case: theta_V clears; report the obstacle line closest to it
            gl, gr = abs(bind_hi[0] - (a_s + t_rel)), abs((a_s + t_rel) - bind_lo[0])
            bind_angle, bind_distance = bind_hi if gl <= gr else bind_lo
    return make_record(
        FreeArea,
        start=s, n_lines=length, first_angle=_wrap(a_s), last_angle=_wrap(a_s + (length - 1) * res),
        width=width, chord=chord, lo=_wrap(a_s + lo_w) if math.isfinite(lo_w) else lo_w,
        hi=_wrap(a_s + hi_w) if math.isfinite(hi_w) else hi_w,
        heading=_wrap(a_s + h_rel), cost=abs(h_rel - t_rel),
        wide_enough=bool(feasible and width >= p.required_width),
        bind_angle=_wrap(bind_angle) if math.isfinite(bind_angle) else bind_angle,
        bind_distance=bind_distance, deflected=deflected,
    )


# lo, hi, width, chord (a_r, d_r, a_l, d_l) or None, bind_lo, bind_hi (angle, distance): see area_bounds
Bounds = tuple[float, float, float, tuple[float, float, float, float] | None, tuple[float, float], tuple[float, float]]


@functools.lru_cache(maxsize=16)
def _chord_cosines(n: int, res: float, k_max: int) -> Array:
    """(k_max, N + k_max) cos of the angle between a line ``i + 1`` lines clockwise of an area's
    first line and one ``o`` lines counter-clockwise of it (Eq. 10's theta_k), computed as
    :func:`area_bounds` would: ``cos(o res - (-1 - i) res)``."""
    table = np.cos(np.arange(n + k_max)[None, :] * res - (-1 - np.arange(k_max))[:, None] * res)
    table.setflags(write=False)
    return table


def _bounds_rows(d: Array, todo_a: NDArray[np.int64], dists: Array, angle0: float, res: float,
                 p: IDWAParams) -> Array:
    """The compiled part of :func:`area_bounds`: for the (A, 6) ``todo_a`` rows (window, run
    index, s, length, kr, kl) of windows at distances ``dists`` (W,) m, the raw (A, 11) rows of
    :func:`omnilab.planning.kernels.bounds_and_chords` (angles rad relative to each area's first
    line, distances m). The bounding lines of all areas are padded to the longest side (at most
    ``chord_lines``) by repeating their last line (duplicates change no min or max); the rules'
    transcendental functions run in numpy between the kernels."""
    n = d.shape[0]
    big_k = int(todo_a[:, 4:].max())
    d = np.ascontiguousarray(d, dtype=float)
    offset = np.empty((todo_a.shape[0], 2 * big_k), dtype=np.int64)
    r = p.robot_half_width + p.clearance
    cosines = _chord_cosines(n, res, p.chord_lines)
    if p.deflection == "square":  # the lines' distance-free terms from the cached table
        work = np.empty((10, todo_a.shape[0], 2 * big_k))
        gather_square_lines(d, dists, todo_a, _square_table(n, angle0, res, r, p.chord_lines), p.chord_lines,
                            offset, work)
        return square_bounds_and_chords(np.arctan2(work[1:5], work[5:9]), work, offset, todo_a, r, res, cosines)
    d_rl = np.empty((todo_a.shape[0], 2 * big_k))
    gather_lines(d, dists, todo_a, offset, d_rl)
    cw, ccw = deflection_angles(d_rl, offset * res + (angle0 + todo_a[:, 2:3] * res), r, p.deflection, side=0)
    return bounds_and_chords(np.ascontiguousarray(cw), np.ascontiguousarray(ccw), offset, d_rl, todo_a, res,
                             cosines)


def area_bounds(d: Array, windows: list[tuple[Runs, float]], angle0: float, res: float,
                p: IDWAParams) -> list[dict[int, Bounds]]:
    """The geometry of every bounded free area of several windows, in one batch (Eqs. 10-14).

    ``d`` (N,) m effective ranges, ``windows`` the (merged runs, distance) of each window, line
    ``k`` at ``angle0 + k res``. For each window a dict from the index of a free run to its
    bounds, angles relative to the run's first line: the admissible heading interval
    ``(lo, hi)`` (both edges cleared, Eq. 14), Eq. 11's width and the chord's two points
    (``(a_r, d_r, a_l, d_l)``; None when the width is unbounded: the area spans more than 180
    degrees) and the binding lines ``(angle, distance)`` of each side. The sector plays no part:
    one batch serves a window's first look, its widened look and the fallback. The bounding
    lines of all areas are padded to the longest side (at most ``chord_lines``) by repeating
    their last line (duplicates change no min or max) and computed at once (A x K lines,
    A x K x K chords). A window with nothing blocked has no bounded area (an empty dict).
    """
    todo = []  # (window, run index, s, length, kr, kl)
    for w, ((starts, lengths, values), _) in enumerate(windows):
        m = len(starts)
        if m == 1:
            continue
        for k in range(m):
            if values[k]:
                continue
            kb = lengths[(k - 1) % m] if m > 2 else lengths[(k + 1) % m] // 2
            kb_l = lengths[(k + 1) % m] if m > 2 else max(1, lengths[(k + 1) % m] - kb)
            todo.append((w, k, starts[k], lengths[k], max(1, min(p.chord_lines, kb)),
                         max(1, min(p.chord_lines, kb_l))))
    out: list[dict[int, Bounds]] = [{} for _ in windows]
    if not todo:
        return out
    todo_a = np.array(todo, dtype=np.int64)
    dists = np.array([dist for _, dist in windows], dtype=float)
    f = _bounds_rows(d, todo_a, dists, angle0, res, p)
    for (w, k, _, length, _, _), (lo, hi, w2, a_ir, d_ir, a_il, d_il, a_ci, d_ci, a_cj, d_cj) in zip(todo, f.tolist()):
        if lo > hi:  # wide enough by Eq. 11 but both edges bind: pass through the middle
            lo = hi = 0.5 * (lo + hi)
        if (length + 1) * res > math.pi:  # the chord would pass behind the robot: never narrow
            width, chord = math.inf, None
        else:
            width, chord = math.sqrt(max(w2, 0.0)), (a_ci, d_ci, a_cj, d_cj)
        out[w][k] = (lo, hi, width, chord, (a_ir, d_ir), (a_il, d_il))
    return out


def free_areas(
    d: Array,
    runs: Runs,
    distance: float,
    angle0: float,
    res: float,
    center: float,
    half_sector: float,
    target: float,
    p: IDWAParams,
    bounds: dict[int, Bounds] | None = None,
) -> list[FreeArea]:
    """The free areas of one window whose free lines meet the sector ``center +- half_sector``.

    ``d`` (N,) m effective ranges, ``runs`` the window's merged runs (:func:`classify`), line ``k``
    at ``angle0 + k res``. Each area carries its width (Eq. 11), its admissible heading interval
    and its heading towards ``target`` (Eqs. 12-14) and its cost (Fig. 17's priority).
    The geometry comes batched from :func:`area_bounds` (pass ``bounds``, this window's dict,
    when it was already computed for the frame; otherwise it is computed here).
    """
    n = d.shape[0]
    starts, lengths, values = runs
    m = len(starts)
    inside = []  # (k, s, length, a_s, c_rel, t_rel) of the free runs that meet the sector
    for k in range(m):
        if values[k]:
            continue
        s, length = starts[k], lengths[k]
        a_s = angle0 + s * res
        mid = 0.5 * (length - 1) * res
        c_rel = _wrap(center - a_s - mid) + mid
        t_rel = _wrap(target - a_s - mid) + mid
        if length == n:
            lo_s, hi_s = c_rel - half_sector, c_rel + half_sector
        else:
            lo_s, hi_s = max(0.0, c_rel - half_sector), min((length - 1) * res, c_rel + half_sector)
        if lo_s > hi_s + 1e-12:
            continue
        if m == 1:  # nothing blocked anywhere: one unbounded area
            return [_area_record(s, length, a_s, t_rel, c_rel, half_sector, c_rel - half_sector,
                                 c_rel + half_sector, math.inf, np.full((2, 2), np.nan), None, None, res, p)]
        inside.append((k, s, length, a_s, c_rel, t_rel))
    if not inside:
        return []
    if bounds is None:
        bounds = area_bounds(d, [(runs, distance)], angle0, res, p)[0]
    out: list[FreeArea] = []
    nan_chord = None
    for k, s, length, a_s, c_rel, t_rel in inside:
        lo, hi, width, ch, (bar, bdr), (bal, bdl) = bounds[k]
        if ch is None:
            nan_chord = chord = np.full((2, 2), np.nan) if nan_chord is None else nan_chord
        else:
            ar, dri, al, dlj = a_s + ch[0], ch[1], a_s + ch[2], ch[3]
            chord = np.array([[dri * math.cos(ar), dri * math.sin(ar)], [dlj * math.cos(al), dlj * math.sin(al)]])
        out.append(_area_record(s, length, a_s, t_rel, c_rel, half_sector, lo, hi, width, chord,
                                (a_s + bar, bdr), (a_s + bal, bdl), res, p))
    return out


def free_areas_reference(
    d: Array,
    runs: Runs,
    distance: float,
    angle0: float,
    res: float,
    center: float,
    half_sector: float,
    target: float,
    p: IDWAParams,
) -> list[FreeArea]:
    """:func:`free_areas` computed area by area (the straightforward form, kept for the tests and
    the benchmark's ratio; the pipeline uses the batched :func:`free_areas`).

    ``d`` (N,) m effective ranges, ``runs`` the window's merged runs (:func:`classify`), line ``k`` at
    ``angle0 + k res``. Each area carries its width (Eq. 11), its admissible heading interval
    and its heading towards ``target`` (Eqs. 12-14) and its cost (Fig. 17's priority).
    """
    n = d.shape[0]
    d = np.minimum(d, distance)  # merged (short free) lines count as blocked at the window edge
    starts, lengths, values = runs
    m = len(starts)
    r = p.robot_half_width + p.clearance
    out: list[FreeArea] = []
    for k in range(m):
        if values[k]:
            continue
        s, length = starts[k], lengths[k]
        a_s = angle0 + s * res
        mid = 0.5 * (length - 1) * res
        c_rel = _wrap(center - a_s - mid) + mid
        t_rel = _wrap(target - a_s - mid) + mid
        # Does the area meet the sector at all?
        if length == n:
            lo_s, hi_s = c_rel - half_sector, c_rel + half_sector
        else:
            lo_s, hi_s = max(0.0, c_rel - half_sector), min((length - 1) * res, c_rel + half_sector)
        if lo_s > hi_s + 1e-12:
            continue
        if m == 1:  # nothing blocked anywhere: one unbounded area
            lo, hi = c_rel - half_sector, c_rel + half_sector
            width, chord = math.inf, np.full((2, 2), np.nan)
            bind_lo = bind_hi = None
        else:
            kb = lengths[(k - 1) % m] if m > 2 else lengths[(k + 1) % m] // 2
            kb_l = lengths[(k + 1) % m] if m > 2 else max(1, lengths[(k + 1) % m] - kb)
            kr, kl = max(1, min(p.chord_lines, kb)), max(1, min(p.chord_lines, kb_l))
            steps_r = np.arange(1, kr + 1)
            steps_l = np.arange(kl)
            idx_r = (s - steps_r) % n
            idx_l = (s + length + steps_l) % n
            a_r = -steps_r * res  # rel. to a_s, clockwise of the area
            a_l = (length + steps_l) * res  # counter-clockwise of the area
            d_r, d_l = d[idx_r], d[idx_l]
            span = (length + 1) * res  # angle between the two edge lines
            if span > math.pi:
                width, chord = math.inf, np.full((2, 2), np.nan)
            else:
                width, i, j = chord_width(d_r, a_r, d_l, a_l)
                chord = np.array([[d_r[i] * math.cos(a_s + a_r[i]), d_r[i] * math.sin(a_s + a_r[i])],
                                  [d_l[j] * math.cos(a_s + a_l[j]), d_l[j] * math.sin(a_s + a_l[j])]])
            del_r = deflection_angles(d_r, a_s + a_r, r, p.deflection, side=-1)
            del_l = deflection_angles(d_l, a_s + a_l, r, p.deflection, side=1)
            bounds_r, bounds_l = a_r + del_r, a_l - del_l
            ir, il = int(np.argmax(bounds_r)), int(np.argmin(bounds_l))
            lo, hi = float(bounds_r[ir]), float(bounds_l[il])
            if lo > hi:  # wide enough by Eq. 11 but both edges bind: pass through the middle
                lo = hi = 0.5 * (lo + hi)
            bind_lo = (a_s + float(a_r[ir]), float(d_r[ir]))
            bind_hi = (a_s + float(a_l[il]), float(d_l[il]))
        lo_w, hi_w = max(lo, c_rel - half_sector), min(hi, c_rel + half_sector)
        feasible = lo_w <= hi_w
        if p.heading_rule == "team":
            h_rel = 0.5 * (lo_w + hi_w) if feasible else 0.5 * (lo + hi)
            if math.isinf(lo) or math.isinf(hi):
                h_rel = min(max(t_rel, lo_w), hi_w)
        else:
            h_rel = min(max(t_rel, lo_w), hi_w) if feasible else 0.5 * (lo + hi)
        deflected = False
        bind_angle, bind_distance = math.nan, math.inf
        if bind_lo is not None:
            if feasible and t_rel > hi_w and hi_w == hi:  # Eq. 14, first case, left obstacle
                deflected, (bind_angle, bind_distance) = True, bind_hi
            elif feasible and t_rel < lo_w and lo_w == lo:  # first case, right obstacle
                deflected, (bind_angle, bind_distance) = True, bind_lo
            else:  # second case: theta_V clears; report the obstacle line closest to it
                gl, gr = abs(bind_hi[0] - (a_s + t_rel)), abs((a_s + t_rel) - bind_lo[0])
                bind_angle, bind_distance = bind_hi if gl <= gr else bind_lo
        out.append(FreeArea(
            start=s, n_lines=length, first_angle=_wrap(a_s), last_angle=_wrap(a_s + (length - 1) * res),
            width=width, chord=chord, lo=_wrap(a_s + lo_w) if math.isfinite(lo_w) else lo_w,
            hi=_wrap(a_s + hi_w) if math.isfinite(hi_w) else hi_w,
            heading=_wrap(a_s + h_rel), cost=abs(h_rel - t_rel),
            wide_enough=bool(feasible and width >= p.required_width),
            bind_angle=_wrap(bind_angle) if math.isfinite(bind_angle) else bind_angle,
            bind_distance=bind_distance, deflected=deflected,
        ))
    return out


def _contains(area: FreeArea, angle: float, res: float) -> bool:
    """Does ``angle`` (rad) lie within the area's free lines (half a line either side)?"""
    rel = (angle - area.first_angle + 0.5 * res) % TWO_PI
    return rel <= area.n_lines * res


def choose_area(areas: list[FreeArea], previous: float | None, p: IDWAParams, res: float) -> int:
    """Index of the chosen area among the wide-enough ones (-1 when there is none).

    Paper (Fig. 17): least cost (deviation from the target); team: most lines (widest). In
    both, the area holding the ``previous`` heading (rad) is kept unless another beats it by more
    than ``hysteresis`` (rad; the team's 4 lines).
    """
    ok = [i for i, a in enumerate(areas) if a.wide_enough]
    if not ok:
        return -1
    if p.choice_rule == "paper":
        score = {i: areas[i].cost for i in ok}
    else:
        score = {i: -areas[i].n_lines * res for i in ok}
    best = min(ok, key=lambda i: score[i])
    if previous is not None:
        for i in ok:
            if _contains(areas[i], previous, res) and score[i] <= score[best] + p.hysteresis:
                return i
    return best


def classify(d: Array, distance: float, p: IDWAParams) -> tuple[NDArray[np.bool_], Runs]:
    """One window's lines against ``distance`` (m): the merged blocked mask (N,) and its runs."""
    return classify_windows(d, (distance,), p)[0]


def classify_windows(d: Array, distances: tuple[float, ...], p: IDWAParams) -> list[tuple[NDArray[np.bool_], Runs]]:
    """:func:`classify` for several windows at once: one compiled pass
    (:func:`omnilab.planning.kernels.merged_runs`) finds the circular runs of every window's
    raw blocked mask (W, N) and merges their short runs as :func:`merge_runs` does."""
    raw = d[None, :] < np.array(distances)[:, None]  # (W, N)
    runs_a, masks = merged_runs(raw, p.min_free_run, p.min_blocked_run)
    flat = runs_a.tolist()
    out = []
    pos = len(distances)
    for w in range(len(distances)):
        seg = flat[pos:pos + 3 * flat[w]]
        pos += 3 * flat[w]
        out.append((masks[w], (seg[0::3], seg[1::3], [v == 1 for v in seg[2::3]])))
    return out


def run_window(
    name: str, d: Array, angle0: float, res: float, distance: float, center: float,
    half_sector: float, target: float, previous: float | None, p: IDWAParams,
    classified: tuple[NDArray[np.bool_], Runs] | None = None, bounds: dict[int, Bounds] | None = None,
    widened: bool = False,
) -> WindowResult:
    """One dynamic window: classify the lines (unless ``classified`` is given for this
    distance), find the free areas in the sector (with this window's :func:`area_bounds` when
    given), choose one, aim."""
    blocked, runs = classified if classified is not None else classify(d, distance, p)
    areas = free_areas(d, runs, distance, angle0, res, center, half_sector, target, p, bounds)
    chosen = choose_area(areas, previous, p, res)
    heading = areas[chosen].heading if chosen >= 0 else target
    return make_record(WindowResult, name=name, center=center, half_sector=half_sector, distance=distance,
                       target=target, blocked=blocked, areas=tuple(areas), chosen=chosen, heading=heading,
                       widened=widened)


@dataclass(frozen=True, eq=False)
class IDWADebug:
    """Everything one IDWA step decided (angles rad in the robot frame, distances m)."""

    goal_robot: Array  # (2,) m
    goal_distance: float  # m
    window1: WindowResult  # dynamic window I (far)
    window2: WindowResult  # dynamic window II (near)
    effective_ranges: Array  # (N,) m, obstacles and (optionally) boundary lines
    theta_V: float  # rad, Eq. 13: direction of the target (signed)
    theta_Vnew: float  # rad, Eq. 14: the final heading
    theta_min: float  # rad, Eq. 12: direction X of the obstacle line closest to the target path
    theta_R: float  # rad, angle between that window's target direction and that line
    D_R: float  # m, distance of that line
    deflected: bool  # Eq. 14's first case applied in window II's (or else window I's) area
    fallback: str  # "" | "no area in window II" | "blocked ahead" | "at goal"
    ahead_distance: float  # m, nearest thing within the ahead cone of the heading
    speed: float  # m/s, |v| decided (before the velocity window)
    v_desired: Array  # (2,) m/s, Eq. 9 of (theta_Vnew, speed)
    v_command: Array  # (3,) the command after the velocity-space dynamic window and limits
    omega: float = 0.0  # rad/s, the rotation decided (omega + the alignment), before the limits
    areas_scored: tuple[tuple[str, int, float, float, bool], ...] = field(default=())  # (window, area, width, cost, chosen)


def velocity_window(v_des: Array, v_now: Array, max_accel: float, dt: float) -> Array:
    """(2,) m/s: the velocity nearest ``v_des`` reachable from ``v_now`` within ``max_accel * dt``
    (the dynamic window V_d of Eq. 3 for a translating omnidirectional base)."""
    return np.array(velocity_step(float(v_des[0]), float(v_des[1]), float(v_now[0]), float(v_now[1]), max_accel, dt))


def velocity_step(vx: float, vy: float, vx_now: float, vy_now: float, max_accel: float,
                  dt: float) -> tuple[float, float]:
    """:func:`velocity_window` on floats: (vx, vy) m/s, the velocity nearest the desired
    ``(vx, vy)`` reachable from ``(vx_now, vy_now)`` within ``max_accel`` (m/s^2) ``* dt`` (s)."""
    dvx, dvy = vx - vx_now, vy - vy_now
    n = math.hypot(dvx, dvy)
    lim = max_accel * dt
    if n > lim:
        dvx, dvy = dvx * (lim / n), dvy * (lim / n)
    return vx_now + dvx, vy_now + dvy


def clamp_command(vx: float, vy: float, omega: float, limits: VelocityLimits) -> tuple[float, float, float]:
    """:func:`omnilab.planning.base.limit_command`'s clamp on three floats, as floats (no
    arrays, no :class:`Command`: this runs every control period); non-finite gives (0, 0, 0)."""
    if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(omega)):
        return 0.0, 0.0, 0.0
    speed = math.hypot(vx, vy)
    if speed > limits.max_speed:
        vx, vy = vx * (limits.max_speed / speed), vy * (limits.max_speed / speed)
    return vx, vy, min(max(omega, -limits.max_omega), limits.max_omega)


def limited_command(vx: float, vy: float, omega: float, limits: VelocityLimits) -> Command:
    """:func:`omnilab.planning.base.limit_command` on three floats (:func:`clamp_command`)."""
    return Command(*clamp_command(vx, vy, omega, limits))


def plan_windows_reference(
    d: Array, angles: Array, far: float, near: float, theta_v: float,
    previous: tuple[float | None, float | None], p: IDWAParams,
) -> tuple[WindowResult, WindowResult, float, str, float, int]:
    """The two dynamic windows of one step in Python (:func:`run_window` look by look, on
    :func:`area_bounds`' dicts): window I (``far`` m) around the target direction ``theta_v``
    (rad), widened when it chose nothing, window II (``near`` m) around window I's heading, and
    when window II chose nothing the widest area of the whole circle; ``d`` (N,) m the effective
    ranges of the lines at ``angles`` (N,) rad (evenly spaced), ``previous`` the headings (rad)
    both windows chose last (None: no hysteresis). Returns (window I, window II, the heading
    theta_Vnew rad, the fallback: "" or "no area in window II", and :func:`ahead_nearest` of the
    heading: the nearest range ahead m, the line nearest the heading). The pipeline runs the
    compiled :func:`plan_windows`; the tests check both give the same records."""
    angle0, res = float(angles[0]), TWO_PI / d.shape[0]
    fallback = ""
    # Both windows' runs in one pass, and the geometry of all their free areas in one batch.
    c1, c2 = classify_windows(d, (far, near), p)
    b1, b2 = area_bounds(d, [(c1[1], far), (c2[1], near)], angle0, res, p)
    w1 = run_window("I", d, angle0, res, far, theta_v, p.far_half_sector, theta_v, previous[0], p, c1, b1)
    if w1.chosen < 0 and p.far_wide_half_sector > p.far_half_sector:
        w1 = run_window("I", d, angle0, res, far, theta_v, p.far_wide_half_sector, theta_v, previous[0], p, c1, b1,
                        widened=True)
    w2 = run_window("II", d, angle0, res, near, w1.heading, p.near_half_sector, w1.heading, previous[1], p, c2, b2)
    if w2.chosen >= 0:
        heading = w2.areas[w2.chosen].heading
    else:
        # Nothing wide enough near: take the widest free area of the whole circle, creeping.
        fallback = "no area in window II"
        wide = run_window("II", d, angle0, res, near, w1.heading, math.pi, w1.heading, None, p, c2, b2)
        if wide.areas:
            best = max(wide.areas, key=lambda a: (a.width if math.isfinite(a.width) else 1e9, -a.cost))
            heading = best.heading
        else:
            heading = w1.heading
    return w1, w2, heading, fallback, *ahead_nearest(angles, d, heading, p.ahead_half_angle)


def plan_windows(
    d: Array, angles: Array, far: float, near: float, theta_v: float,
    previous: tuple[float | None, float | None], p: IDWAParams,
) -> tuple[WindowResult, WindowResult, float, str, float, int]:
    """:func:`plan_windows_reference` compiled: one pass finds both windows' merged runs
    (:func:`omnilab.planning.kernels.merged_runs`), one their bounded areas' lines
    (:func:`~omnilab.planning.kernels.square_gather`, or :func:`_bounds_rows` for the other
    deflection rules), one kernel the areas' geometry and every look of both windows
    (:func:`omnilab.planning.kernels.square_looks`, :func:`~omnilab.planning.kernels.window_looks`);
    the records are built from its one output array."""
    n = d.shape[0]
    angle0, res = float(angles[0]), TWO_PI / n
    dists = np.array((far, near))
    prev1, prev2 = previous
    looks = (theta_v, prev1 is not None, 0.0 if prev1 is None else prev1, prev2 is not None,
             0.0 if prev2 is None else prev2, p.far_half_sector, p.far_wide_half_sector, p.near_half_sector,
             p.hysteresis, p.required_width, p.heading_rule == "team", p.choice_rule == "team", angles, d,
             p.ahead_half_angle)
    runs_a, masks = merged_runs(d[None, :] < dists[:, None], p.min_free_run, p.min_blocked_run)
    if p.deflection == "square":  # two kernels around numpy's arctan2
        r = p.robot_half_width + p.clearance
        state, work = square_gather(d, dists, runs_a, p.chord_lines, _square_table(n, angle0, res, r, p.chord_lines))
        out = square_looks(np.arctan2(work[1:5], work[5:9]), work, state, r, res, _chord_cosines(n, res, p.chord_lines),
                           n, angle0, *looks)
    else:
        todo_a = area_todo(runs_a, 2, p.chord_lines)
        f = _bounds_rows(d, todo_a, dists, angle0, res, p) if todo_a.shape[0] else _NO_ROWS
        out = window_looks(runs_a, todo_a, f, n, angle0, res, *looks)
    vals = out.tolist()
    n1, n2, c1, c2, widened, fell_back, h1, half1, h2, heading, ahead, k_line = vals[:LOOKS_HEADER]
    n1, n2, c1, c2 = int(n1), int(n2), int(c1), int(c2)
    chords = out[LOOKS_HEADER:].reshape(n1 + n2, AREA_ROW)[:, 13:].reshape(n1 + n2, 2, 2)
    areas = []
    for q in range(n1 + n2):
        st, ln, we, de, fa, la, wd, lo, hi, hd, co, ba, bd = vals[LOOKS_HEADER + AREA_ROW * q:
                                                                  LOOKS_HEADER + AREA_ROW * q + 13]
        areas.append(make_record(FreeArea, start=int(st), n_lines=int(ln), first_angle=fa, last_angle=la, width=wd,
                                 chord=chords[q], lo=lo, hi=hi, heading=hd, cost=co, wide_enough=we == 1.0,
                                 bind_angle=ba, bind_distance=bd, deflected=de == 1.0))
    w1 = make_record(WindowResult, name="I", center=theta_v, half_sector=half1, distance=far, target=theta_v,
                     blocked=masks[0], areas=tuple(areas[:n1]), chosen=c1, heading=h1, widened=widened == 1.0)
    w2 = make_record(WindowResult, name="II", center=h1, half_sector=p.near_half_sector, distance=near, target=h1,
                     blocked=masks[1], areas=tuple(areas[n1:]), chosen=c2, heading=h2, widened=False)
    return w1, w2, heading, "no area in window II" if fell_back else "", ahead, int(k_line)


def idwa_plan(
    scan: Scan, goal_robot: Array, velocity_robot: Array, dt: float, p: IDWAParams,
    limits: VelocityLimits, previous: tuple[float | None, float | None] = (None, None),
) -> IDWADebug:
    """One IDWA step (pure): the two windows, the heading (Eqs. 12-14), speed and command."""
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
    # Obstacles beyond the target do not block the way to it.
    far = min(p.far_distance, max(p.near_distance, dist_goal + p.robot_half_width))
    near = min(p.near_distance, max(2.0 * p.robot_half_width, dist_goal + p.robot_half_width))
    w1, w2, heading, fallback, ahead, k_line = plan_windows(d, scan.angles, far, near, theta_v, previous, p)
    # Eq. 14's record: the window whose heading was deflected (II before I), else II's binding line.
    deflected, theta_min, d_r, w_ref = False, math.nan, math.inf, w2
    for w in (w2, w1):
        if w.chosen >= 0 and w.areas[w.chosen].deflected:
            deflected, w_ref = True, w
            break
    if w_ref.chosen >= 0:
        theta_min, d_r = w_ref.areas[w_ref.chosen].bind_angle, w_ref.areas[w_ref.chosen].bind_distance
    theta_r = abs(_wrap(w_ref.target - theta_min)) if math.isfinite(theta_min) else math.nan
    # Speed: the configured speed, slowed when something is close ahead.
    frac = min(max((ahead - p.stop_distance) / (p.slow_distance - p.stop_distance), 0.0), 1.0)
    speed = p.min_speed + (p.speed - p.min_speed) * frac
    # Never aim straight into a line blocked within the safe distance.
    if d[k_line] < p.slow_distance:
        speed, fallback = 0.0, "blocked ahead"
    if dist_goal < p.goal_tolerance:
        speed, fallback = 0.0, "at goal"
    speed = min(speed, limits.max_speed)
    v_des = omni_velocity(heading, speed)  # Eq. 9
    vx, vy = v_des.tolist()
    if p.accel_window:
        vx, vy = velocity_step(vx, vy, vx_now, vy_now, limits.max_accel, dt)
    omega = p.omega
    if p.align_gain > 0.0 and speed > 0.0:  # turn a face square to the heading (section 6)
        quarter = 0.5 * math.pi
        omega += p.align_gain * (heading - quarter * round(heading / quarter))
        if p.accel_window:
            step = limits.max_alpha * dt
            omega = min(max(omega, omega_now - step), omega_now + step)
    v_cmd = clamp_command(vx, vy, omega, limits)
    scored = tuple((w.name, i, a.width, a.cost, i == w.chosen) for w in (w1, w2) for i, a in enumerate(w.areas))
    return make_record(
        IDWADebug, goal_robot=goal, goal_distance=dist_goal, window1=w1, window2=w2, effective_ranges=d,
        theta_V=theta_v, theta_Vnew=heading, theta_min=theta_min, theta_R=theta_r, D_R=d_r,
        deflected=deflected, fallback=fallback, ahead_distance=ahead, speed=speed, v_desired=v_des,
        v_command=np.array(v_cmd), omega=omega, areas_scored=scored,
    )


class IDWA:
    """The improved DWA as a :class:`~omnilab.planning.base.Planner`; remembers the headings
    both windows chose last (the gap hysteresis)."""

    name = "idwa"

    def __init__(self, params: IDWAParams | None = None, limits: VelocityLimits | None = None) -> None:
        self.params = params or IDWAParams()
        self.limits = limits or VelocityLimits(max_speed=max(self.params.speed, 1e-3))
        self._previous: tuple[float | None, float | None] = (None, None)

    def reset(self) -> None:
        self._previous = (None, None)

    def plan(self, scan: Scan, goal_robot: Array, velocity_robot: Array, dt: float) -> IDWADebug:
        scan = scan.for_planning()  # unusable lines: no freer than their neighbours (omnilab.scan)
        previous = self._previous
        if self.params.align_gain > 0.0 or self.params.omega != 0.0:  # the frame turned since
            yaw = float(np.asarray(velocity_robot, dtype=float).reshape(-1)[2]) * dt
            previous = tuple(None if h is None else _wrap(h - yaw) for h in previous)  # type: ignore[assignment]
        dbg = idwa_plan(scan, goal_robot, velocity_robot, dt, self.params, self.limits, previous)
        prev1 = dbg.window1.heading if dbg.window1.chosen >= 0 else None
        prev2 = dbg.theta_Vnew if dbg.window2.chosen >= 0 else None
        self._previous = (prev1, prev2)
        return dbg

    def step(self, scan: Scan, goal_robot: Array, velocity_robot: Array, dt: float) -> PlanResult:
        dbg = self.plan(scan, goal_robot, velocity_robot, dt)
        return PlanResult(Command(*map(float, dbg.v_command)), dbg)
