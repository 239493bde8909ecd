"""Free areas of one dynamic window: runs of free lines, their widths (Eqs. 10-11) and the
heading in each (Eqs. 12-14). Small typed functions, compiled by numba: the one form that is
read, taught (notebook 05) and run.

1. **Runs** (Fig. 17). Against a window's distance each scan line is *blocked* (an obstacle, or
   a red boundary line, nearer than the distance) or *free*. Short runs are merged: blocked runs
   shorter than ``min_blocked_run`` lines become free (the mirror's support struts), then free
   runs shorter than ``min_free_run`` lines (the team's 4) become blocked. Each run of free
   lines, taken round the circle, is a free area, bounded on its right (clockwise) and left
   (counter-clockwise) by the scan lines of two obstacles.
2. **Width** (Fig. 18, Eqs. 10-11): the shortest chord between the scan-line points of the two
   bounding obstacles over all i*j pairs of their lines (law of cosines)::

       D_k = sqrt(R_i^2 + L_j^2 - 2 R_i L_j cos(theta_k)),   W = min_k D_k

   Up to ``chord_lines`` lines of each obstacle, those nearest the gap, take part (ranges capped
   at the window's distance: a short free run merged into an obstacle counts at the window's
   edge). An area spanning more than 180 degrees is never narrow (its chord passes behind the
   robot).
3. **Heading** (Fig. 19, Eqs. 12-14). ``theta_V`` points at the target (Eq. 13). The robot's
   half-width ``r`` clears an obstacle line at direction ``X``, distance ``D_R`` when
   ``r <= D_R tan(theta_R)``, ``theta_R = |theta_V - X|`` (Eq. 14, second case: the heading
   stays ``theta_V``); otherwise it is deflected to ``X -+ atan(|r / D_R|)`` (first case, away
   from the obstacle, into the gap). Every line of both bounding obstacles gives one such edge;
   together they leave the admissible interval ``[lo, hi]`` and ``theta_Vnew`` is ``theta_V``
   clipped into it: Eq. 14's case split, line by line. *Our reading of X*: the line that binds
   (Eq. 12's ``theta_min``). When the two edges leave nothing although Eq. 11's chord is wide
   enough, the heading goes where the crossed rule (ours, :data:`CROSSED_RULES`,
   ``IDWAParams.crossed``) puts it: the middle of the two bounds by default.

The deflection rules (:data:`DEFLECTIONS`, :func:`deflection`): ``"atan"`` the paper's
``atan(r / D_R)``; ``"asin"`` the team's ``asin(r / d)`` (exact for a round robot);
``"square"`` the exact cone of directions in which the square body (half-side r, not turning)
would touch the point (:func:`square_cone`). ``r`` is ``robot_half_width + clearance``.

**Records, not columns.** Runs are a :class:`Runs` NamedTuple; a window's area geometry is an
array of :data:`GEOMETRY` records and its free areas an array of :data:`AREA` records (numpy
structured dtypes, read and written by field name in the compiled code as in Python). Rules
are passed as their index in :data:`DEFLECTIONS` / :data:`CROSSED_RULES`.

**Compiled.** Every function here is ``numba.njit`` (``cache=True``: compiled once, then loaded
from ``__pycache__``; ``error_model="numpy"``: ``r / 0`` is ``inf`` as in numpy). Each is a
plain Python function too (``f.py_func``), and tests/idwa_reference.py holds the plain-numpy
reading of the same steps that these are checked against, bit for bit.

Angles of an area are kept relative to its first free line (``a_s``) while it is worked out,
then wrapped into [-pi, pi) by :func:`wrap`, the one angle wrapping of the planners. Scans must
have evenly spaced lines (:func:`omnilab.scan.line_angles`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from omnilab.scan import Scan

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
TWO_PI = 2.0 * math.pi
DEFLECTIONS = ("atan", "asin", "square")  # the rules of deflection(), by index
CROSSED_RULES = ("middle", "nearer", "weighted")  # area_geometry's heading when both edges bind (lo > hi)
ATAN, ASIN, SQUARE = 0, 1, 2  # DEFLECTIONS' indices
MIDDLE, NEARER, WEIGHTED = 0, 1, 2  # CROSSED_RULES' indices

# One bounded free area's geometry, the same for every look of its window (angles rad relative
# to the area's first free line, distances m).
GEOMETRY = np.dtype([
    ("lo", np.float64),  # most clockwise admissible heading (the right obstacle cleared)
    ("hi", np.float64),  # most counter-clockwise admissible heading (the left obstacle cleared)
    ("width", np.float64),  # Eq. 11 (inf: the area spans more than 180 degrees)
    ("has_chord", np.bool_),  # the width is a chord (not inf)
    ("chord_right_angle", np.float64), ("chord_right_distance", np.float64),  # the chord's right end
    ("chord_left_angle", np.float64), ("chord_left_distance", np.float64),  # and its left end
    ("bind_right_angle", np.float64), ("bind_right_distance", np.float64),  # the right line that sets lo
    ("bind_left_angle", np.float64), ("bind_left_distance", np.float64),  # the left line that sets hi
])

# One free area seen in one window's sector (Fig. 17): FreeArea's fields (records.py), the
# chord's two points as (right_x, right_y), (left_x, left_y) m in the robot frame.
AREA = np.dtype([
    ("start", np.int64), ("n_lines", np.int64),  # its first (most clockwise) free line, how many
    ("first_angle", np.float64), ("last_angle", np.float64),  # rad, robot frame
    ("width", np.float64),  # m, Eq. 11 (inf: unbounded)
    ("right_x", np.float64), ("right_y", np.float64), ("left_x", np.float64), ("left_y", np.float64),
    ("lo", np.float64), ("hi", np.float64),  # rad, the admissible headings within the sector
    ("heading", np.float64),  # rad, theta_Vnew in this area (Eq. 14)
    ("cost", np.float64),  # rad, |heading - target|: Fig. 17's priority
    ("wide_enough", np.bool_),  # width >= 2 r + margin and lo <= hi
    ("bind_angle", np.float64), ("bind_distance", np.float64),  # X and D_R of Eq. 12-14
    ("deflected", np.bool_),  # Eq. 14's first case
])

compiled = njit(cache=True, nogil=True, error_model="numpy")  # how every IDWA step is compiled


class Runs(NamedTuple):
    """Circular runs of equal values of a (N,) mask, in index order (neighbours in the arrays
    are neighbours on the circle): only the first ``count`` entries count."""

    start: IntArray  # first line of each run
    length: IntArray  # its number of lines
    blocked: BoolArray  # its value
    count: int


@compiled
def wrap(a: float) -> float:
    """``a`` (rad) wrapped into [-pi, pi): the one angle wrapping of the planners."""
    return (a + math.pi) % TWO_PI - math.pi


def effective_ranges(scan: Scan, boundary_as_obstacle: bool = True) -> Array:
    """(N,) m: distance to the first thing to avoid along each line (obstacle, or boundary line)."""
    if boundary_as_obstacle:
        return np.minimum(scan.ranges, scan.boundary)
    return np.asarray(scan.ranges)


# ----------------------------------------------------------------------------- 1. runs


@compiled
def circular_runs(mask: BoolArray) -> Runs:
    """The runs of equal values of a circular (N,) mask. One value: one run (0, N)."""
    n = mask.shape[0]
    start = np.empty(max(n, 1), dtype=np.int64)
    count = 0
    for i in range(n):
        if mask[i] != mask[i - 1]:  # i - 1 = -1: line N - 1
            start[count] = i
            count += 1
    length = np.empty(max(count, 1), dtype=np.int64)
    blocked = np.empty(max(count, 1), dtype=np.bool_)
    if count == 0:
        start[0], length[0], blocked[0] = 0, n, mask[0]
        return Runs(start, length, blocked, 1)
    for k in range(count):
        length[k] = (start[k + 1] if k + 1 < count else start[0] + n) - start[k]
        blocked[k] = mask[start[k]]
    return Runs(start, length, blocked, count)


@compiled
def flip_short(runs: Runs, n: int, value: bool, min_len: int) -> Runs:
    """Runs of ``value`` shorter than ``min_len`` take their neighbours' value; equal neighbours
    are joined (circularly)."""
    m = runs.count
    if m < 2:
        return runs
    start = np.empty(m, dtype=np.int64)
    length = np.empty(m, dtype=np.int64)
    blocked = np.empty(m, dtype=np.bool_)
    c = 0
    for k in range(m):
        v = runs.blocked[k]
        if v == value and runs.length[k] < min_len:
            v = not v
        if c > 0 and blocked[c - 1] == v:
            length[c - 1] += runs.length[k]
        else:
            start[c], length[c], blocked[c] = runs.start[k], runs.length[k], v
            c += 1
    if c > 1 and blocked[0] == blocked[c - 1]:  # the circle closes: the last run joins the first
        start[0] = start[c - 1]
        length[0] += length[c - 1]
        c -= 1
    if c == 1:
        start[0], length[0] = 0, n
    return Runs(start, length, blocked, c)


@compiled
def merge_runs(runs: Runs, n: int, min_free_run: int, min_blocked_run: int) -> Runs:
    """Merge short runs into their neighbours: first blocked runs shorter than
    ``min_blocked_run`` become free, then free runs shorter than ``min_free_run`` blocked."""
    return flip_short(flip_short(runs, n, True, min_blocked_run), n, False, min_free_run)


@compiled
def runs_mask(runs: Runs, n: int) -> BoolArray:
    """(N,) the circular mask the runs describe."""
    mask = np.empty(n, dtype=np.bool_)
    for k in range(runs.count):
        for t in range(runs.length[k]):
            mask[(runs.start[k] + t) % n] = runs.blocked[k]
    return mask


@compiled
def classify(d: Array, distance: float, min_free_run: int, min_blocked_run: int) -> tuple[BoolArray, Runs]:
    """One window's lines against ``distance`` (m): the merged blocked mask (N,) and its runs."""
    n = d.shape[0]
    runs = merge_runs(circular_runs(d < distance), n, min_free_run, min_blocked_run)
    return runs_mask(runs, n), runs


# ----------------------------------------------------------------------------- 2. widths


@compiled
def chord_width(r_right: Array, a_right: Array, r_left: Array, a_left: Array) -> tuple[float, int, int]:
    """Eqs. (10)-(11): the shortest distance (m) between the scan-line points of two obstacles.

    ``r_right`` (I,) m at angles ``a_right`` (I,) rad, ``r_left`` (J,) m at ``a_left`` (J,) rad;
    all i*j pairs ``D = sqrt(R_i^2 + L_j^2 - 2 R_i L_j cos(theta_k))`` with ``theta_k`` the angle
    between the two lines. Returns (W, i, j) with the indices of the (first) pair that gives it.
    """
    best, bi, bj = np.inf, 0, 0
    for i in range(r_right.shape[0]):
        for j in range(r_left.shape[0]):
            d2 = r_right[i] ** 2 + r_left[j] ** 2 - 2.0 * r_right[i] * r_left[j] * math.cos(a_left[j] - a_right[i])
            if d2 < best:
                best, bi, bj = d2, i, j
    return math.sqrt(max(best, 0.0)), bi, bj


# ----------------------------------------------------------------------------- 3. headings


@compiled
def square_cone(d: float, angle: float, r: float) -> tuple[float, float]:
    """The square rule: how far (rad, clockwise and counter-clockwise) a heading must stay from
    the point at distance ``d`` (m) and direction ``angle`` (rad) so that the square body of
    half-side ``r`` (m), translating without turning, passes it.

    Seen from the line's direction u, each body corner q sees the point p = d u at the angle
    ``atan2(cross(u, p - q), dot(u, p - q))``; the body touches p exactly for headings between
    the widest corner on either side. Both are clipped to [0, pi/2]; a point within the body,
    ``max(|d cos|, |d sin|) <= r``, gets pi/2 on both sides."""
    c, s = math.cos(angle), math.sin(angle)
    widest, narrowest = -np.inf, np.inf
    for sx, sy in ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)):
        qx, qy = r * sx, r * sy  # the corner
        rel = math.atan2(-(c * qy - s * qx), d - (c * qx + s * qy))  # cross(u, p - q), dot(u, p - q)
        widest, narrowest = max(widest, rel), min(narrowest, rel)
    floor = 0.5 * math.pi if d * max(abs(c), abs(s)) <= r else 0.0
    return max(min(widest, 0.5 * math.pi), floor), max(min(-narrowest, 0.5 * math.pi), floor)


@compiled
def deflection(d: float, angle: float, r: float, rule: int) -> tuple[float, float]:
    """(clockwise, counter-clockwise) rad: how far a heading must stay from the obstacle line at
    distance ``d`` m, direction ``angle`` rad, to clear it with half-width ``r`` (m), by rule
    ``DEFLECTIONS[rule]``. An obstacle counter-clockwise of a gap bounds the heading at
    ``angle - ccw``, one clockwise of it at ``angle + cw``. Both in [0, pi/2]."""
    if rule == ATAN:  # Eq. 14: atan(|r / D_R|)
        a = math.atan(r / d)
        return a, a
    if rule == ASIN:  # the team's: the path passes at lateral distance r
        a = math.asin(min(r / d, 1.0))
        return a, a
    return square_cone(d, angle, r)


@compiled
def bounding_lines(runs: Runs, k: int, chord_lines: int) -> tuple[int, int]:
    """How many lines of the right and left obstacles of free run ``k`` take part (at most
    ``chord_lines``). With two runs only, the one blocked run bounds the area on both sides and
    is shared between them."""
    m = runs.count
    if m > 2:
        kr, kl = runs.length[(k - 1) % m], runs.length[(k + 1) % m]
    else:
        kr = runs.length[(k + 1) % m] // 2
        kl = max(1, runs.length[(k + 1) % m] - kr)
    return max(1, min(chord_lines, kr)), max(1, min(chord_lines, kl))


@compiled
def crossed_heading(lo: float, hi: float, d_right: float, d_left: float, crossed: int) -> float:
    """Ours: the heading (rad) when both edges bind (``lo > hi``) although Eq. 11's chord is wide
    enough, by ``CROSSED_RULES[crossed]``: the ``"middle"`` of the two bounds, the bound of the
    ``"nearer"`` binding line (the middle on a tie; distances ``d_right``, ``d_left`` m), or the
    two bounds' mean ``"weighted"`` by the other line's distance (nearer the nearer line's)."""
    if crossed == NEARER and d_right != d_left:  # clear the nearer obstacle
        return lo if d_right < d_left else hi
    if crossed == WEIGHTED:
        return (lo * d_left + hi * d_right) / (d_left + d_right)
    return 0.5 * (lo + hi)  # pass through the middle


@compiled
def area_geometry(g: np.void, d: Array, start: int, length: int, kr: int, kl: int, angle0: float, res: float,
                  r: float, rule: int, crossed: int) -> None:
    """Eqs. 10-14's geometry of the free area of ``length`` lines from line ``start``, bounded by
    ``kr`` lines on its right and ``kl`` on its left, into the :data:`GEOMETRY` record ``g``;
    ``d`` (N,) m the ranges capped at the window's distance, line ``k`` at ``angle0 + k res``;
    ``crossed``: :func:`crossed_heading`'s rule."""
    n = d.shape[0]
    a_s = angle0 + start * res
    a_r, d_r = np.empty(kr), np.empty(kr)  # the right obstacle's lines, nearest the gap first
    for i in range(kr):
        a_r[i], d_r[i] = -((i + 1) * res), d[(start - i - 1) % n]  # angles relative to a_s
    a_l, d_l = np.empty(kl), np.empty(kl)  # the left obstacle's
    for j in range(kl):
        a_l[j], d_l[j] = (length + j) * res, d[(start + length + j) % n]
    g.has_chord = (length + 1) * res <= math.pi  # else the chord would pass behind the robot
    if g.has_chord:
        g.width, i, j = chord_width(d_r, a_r, d_l, a_l)
        g.chord_right_angle, g.chord_right_distance = a_r[i], d_r[i]
        g.chord_left_angle, g.chord_left_distance = a_l[j], d_l[j]
    else:
        g.width = np.inf
    lo, ir = -np.inf, 0  # the right obstacle's edge: the most counter-clockwise of its bounds
    for i in range(kr):
        cw, _ = deflection(d_r[i], a_s + a_r[i], r, rule)
        if a_r[i] + cw > lo:
            lo, ir = a_r[i] + cw, i
    hi, il = np.inf, 0  # the left obstacle's: the most clockwise
    for j in range(kl):
        _, ccw = deflection(d_l[j], a_s + a_l[j], r, rule)
        if a_l[j] - ccw < hi:
            hi, il = a_l[j] - ccw, j
    if lo > hi:  # wide enough by Eq. 11 but both edges bind
        lo = hi = crossed_heading(lo, hi, d_r[ir], d_l[il], crossed)
    g.lo, g.hi = lo, hi
    g.bind_right_angle, g.bind_right_distance = a_r[ir], d_r[ir]
    g.bind_left_angle, g.bind_left_distance = a_l[il], d_l[il]


@compiled
def window_geometry(d: Array, runs: Runs, distance: float, angle0: float, res: float, r: float, rule: int,
                    chord_lines: int, crossed: int) -> NDArray[np.void]:
    """:func:`area_geometry` of every bounded free run of a window at ``distance`` (m): a
    :data:`GEOMETRY` record per run (those of blocked runs, and of a single run, unset)."""
    geo = np.empty(max(runs.count, 1), dtype=GEOMETRY)
    if runs.count == 1:
        return geo
    capped = np.minimum(d, distance)
    for k in range(runs.count):
        if not runs.blocked[k]:
            kr, kl = bounding_lines(runs, k, chord_lines)
            area_geometry(geo[k], capped, runs.start[k], runs.length[k], kr, kl, angle0, res, r, rule, crossed)
    return geo


@compiled
def area_heading(a: np.void, start: int, length: int, a_s: float, res: float, center: float, half_sector: float,
                 target: float, bounded: bool, g: np.void, heading_team: bool, required_width: float) -> bool:
    """The free area seen in the sector ``center +- half_sector`` (rad) with its heading towards
    ``target`` (rad) into the :data:`AREA` record ``a``: Eq. 14 clipped into the area and the
    sector. False (``a`` unset) when the area's free lines do not meet the sector. ``g``: its
    :data:`GEOMETRY` record; ``bounded`` False: an unbounded area (nothing blocked, ``g``
    unused). ``heading_team``: the team's heading, the middle of the admissible headings."""
    mid = 0.5 * (length - 1) * res
    c_rel = wrap(center - a_s - mid) + mid  # the sector's centre and the target, relative to a_s,
    t_rel = wrap(target - a_s - mid) + mid  # taken on the side nearest the area's middle
    if bounded:
        lo_s, hi_s = max(0.0, c_rel - half_sector), min((length - 1) * res, c_rel + half_sector)
    else:  # the whole circle
        lo_s, hi_s = c_rel - half_sector, c_rel + half_sector
    if lo_s > hi_s + 1e-12:
        return False
    if bounded:
        lo, hi, width = g.lo, g.hi, g.width
    else:
        lo, hi, width = c_rel - half_sector, c_rel + half_sector, np.inf
    lo_w, hi_w = max(lo, c_rel - half_sector), min(hi, c_rel + half_sector)
    feasible = lo_w <= hi_w
    if not feasible:
        h_rel = 0.5 * (lo + hi)
    elif heading_team and bounded:  # the middle of the narrowed edges
        h_rel = 0.5 * (lo_w + hi_w)
    else:  # Eq. 14: the target, clipped into the admissible headings
        h_rel = min(max(t_rel, lo_w), hi_w)
    a.deflected, a.bind_angle, a.bind_distance = False, np.nan, np.inf
    a.right_x, a.right_y, a.left_x, a.left_y = np.nan, np.nan, np.nan, np.nan
    if bounded:
        if feasible and t_rel > hi_w and hi_w == hi:  # Eq. 14, first case: the left obstacle binds
            a.deflected, bind, a.bind_distance = True, g.bind_left_angle, g.bind_left_distance
        elif feasible and t_rel < lo_w and lo_w == lo:  # first case: the right obstacle binds
            a.deflected, bind, a.bind_distance = True, g.bind_right_angle, g.bind_right_distance
        elif abs(g.bind_left_angle - t_rel) <= abs(t_rel - g.bind_right_angle):  # second case: theta_V
            bind, a.bind_distance = g.bind_left_angle, g.bind_left_distance  # clears; the line closest
        else:  # to it (Eq. 12)
            bind, a.bind_distance = g.bind_right_angle, g.bind_right_distance
        a.bind_angle = wrap(a_s + bind)
        if g.has_chord:
            a.right_x = g.chord_right_distance * math.cos(a_s + g.chord_right_angle)
            a.right_y = g.chord_right_distance * math.sin(a_s + g.chord_right_angle)
            a.left_x = g.chord_left_distance * math.cos(a_s + g.chord_left_angle)
            a.left_y = g.chord_left_distance * math.sin(a_s + g.chord_left_angle)
    a.start, a.n_lines = start, length
    a.first_angle, a.last_angle = wrap(a_s), wrap(a_s + (length - 1) * res)
    a.width = width
    a.lo = wrap(a_s + lo_w) if np.isfinite(lo_w) else lo_w
    a.hi = wrap(a_s + hi_w) if np.isfinite(hi_w) else hi_w
    a.heading, a.cost = wrap(a_s + h_rel), abs(h_rel - t_rel)
    a.wide_enough = feasible and width >= required_width
    return True


@compiled
def free_areas(out: NDArray[np.void], row0: int, runs: Runs, geo: NDArray[np.void], angle0: float, res: float,
               center: float, half_sector: float, target: float, heading_team: bool, required_width: float) -> int:
    """The free areas of one window whose free lines meet the sector ``center +- half_sector``
    (rad), each with its heading towards ``target`` (rad) and its cost (Fig. 17's priority: the
    deviation from the target), into the :data:`AREA` records ``out[row0:]``; returns how many.
    ``runs`` the window's merged runs, ``geo`` its :func:`window_geometry`."""
    count = 0
    for k in range(runs.count):
        if not runs.blocked[k] and area_heading(out[row0 + count], runs.start[k], runs.length[k],
                                                angle0 + runs.start[k] * res, res, center, half_sector, target,
                                                runs.count > 1, geo[k], heading_team, required_width):
            count += 1
    return count
