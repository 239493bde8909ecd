"""The IDWA windows' compiled twin (numba): :func:`plan_windows_twin`.

One IDWA step works on a handful of free areas of up to ``2 chord_lines`` bounding lines each:
arrays far too small for numpy's per-call overhead (a microsecond or two per call, dozens of
calls a step). The twin does the same step as the readable form of
:mod:`omnilab.planning.idwa` (:func:`~omnilab.planning.idwa.windows.plan_windows` with
:mod:`~omnilab.planning.idwa.areas`) in loops, in one compiled call: the runs of both windows and
their merging, every bounded area's geometry (Eq. 11's chord, Eq. 14's admissible headings by
the deflection rule), the looks of both windows (the areas meeting each sector, the heading
clipped into them, the costs, the choice with its hysteresis, window I widened, the fallback)
and the ahead cone of the final heading. It mirrors the readable form function by function
(the names say which) and makes the same decisions; values agree to rounding (libm's scalar
``atan2`` here, numpy's vectorised one there), checked on simulator scans and Hypothesis scans
by tests/test_kernels.py.

A new deflection rule goes into :func:`_deflection` (and
:func:`omnilab.planning.idwa.areas.deflection_angles`), with its code in :data:`RULES` (its index).

Compiled with ``cache=True`` (machine code kept in ``__pycache__``), so only the first run after
a change compiles (some seconds); arguments have fixed types (float64 / bool arrays, NamedTuples
of scalars), so nothing recompiles for new shapes.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from omnilab.planning.idwa.areas import CROSSED_RULES

if TYPE_CHECKING:
    from omnilab.planning.idwa.params import IDWAParams

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
RULES = ("atan", "asin", "square")  # the deflection rules the twin implements, by code (index)


class TwinParams(NamedTuple):
    """The parameters of one step's windows, as the twin takes them (angles rad, lengths m)."""

    far_half_sector: float
    far_wide_half_sector: float
    near_half_sector: float
    hysteresis: float
    required_width: float
    heading_team: bool  # heading_rule == "team"
    choice_team: bool  # choice_rule == "team"
    rule: int  # RULES.index(deflection)
    r: float  # robot_half_width + clearance
    chord_lines: int
    min_free_run: int
    min_blocked_run: int
    ahead_half_angle: float
    has_prev1: bool  # window I's previous heading is known
    prev1: float
    has_prev2: bool
    prev2: float
    may_widen: bool  # window I may widen when its sector has no wide enough area
    keep_wide: bool  # window I looks widened whatever its sector has
    crossed: int  # CROSSED_RULES.index(crossed_rule)


class TwinAreas(NamedTuple):
    """The free areas of window I's final look, then window II's, one entry each
    (:class:`omnilab.planning.idwa.records.FreeArea`'s fields as arrays)."""

    start: IntArray
    n_lines: IntArray
    first_angle: Array
    last_angle: Array
    width: Array
    chord: Array  # (A, 2, 2) m
    lo: Array
    hi: Array
    heading: Array
    cost: Array
    wide_enough: BoolArray
    bind_angle: Array
    bind_distance: Array
    deflected: BoolArray


class TwinWindows(NamedTuple):
    """Both windows of one step (:class:`omnilab.planning.idwa.windows.WindowsDecision`)."""

    areas: TwinAreas
    n_areas1: int  # the first n_areas1 areas are window I's
    chosen1: int  # index into window I's areas, -1: none
    chosen2: int  # index into window II's areas, -1: none
    widened: bool  # window I widened its sector
    half_sector1: float  # rad, window I's (final) half sector
    heading1: float  # rad, window I's heading
    heading2: float  # rad, window II's heading
    heading: float  # rad, theta_Vnew
    fell_back: bool  # window II chose nothing: the widest area of the circle
    ahead: float  # m
    heading_line: int
    blocked: BoolArray  # (2, N) the merged blocked masks of windows I and II
    narrow_found: bool  # window I's own sector had a wide enough area


def twin_params(p: IDWAParams, previous: tuple[float | None, float | None], may_widen: bool = True,
                keep_wide: bool = False) -> TwinParams:
    """The twin's parameters from :class:`~omnilab.planning.idwa.params.IDWAParams`."""
    if p.deflection not in RULES:
        raise ValueError(f"the compiled twin has no deflection rule {p.deflection!r}: one of {tuple(RULES)}")
    prev1, prev2 = previous
    return TwinParams(float(p.far_half_sector), float(p.far_wide_half_sector), float(p.near_half_sector),
                      float(p.hysteresis), float(p.required_width), p.heading_rule == "team",
                      p.choice_rule == "team", RULES.index(p.deflection), float(p.robot_half_width + p.clearance),
                      int(p.chord_lines), int(p.min_free_run), int(p.min_blocked_run), float(p.ahead_half_angle),
                      prev1 is not None, 0.0 if prev1 is None else float(prev1),
                      prev2 is not None, 0.0 if prev2 is None else float(prev2), bool(may_widen), bool(keep_wide),
                      CROSSED_RULES.index(p.crossed_rule))


def plan_windows_twin(d: Array, angles: Array, far: float, near: float, theta_v: float,
                      previous: tuple[float | None, float | None], p: IDWAParams, may_widen: bool = True,
                      keep_wide: bool = False) -> TwinWindows:
    """The compiled :func:`omnilab.planning.idwa.windows.plan_windows`: ``d`` (N,) m the
    effective ranges of the evenly spaced lines ``angles`` (N,) rad, windows at ``far`` and
    ``near`` m, target direction ``theta_v`` rad, ``previous`` the headings both windows chose
    last (None: no hysteresis), ``may_widen`` and ``keep_wide`` window I's widening."""
    d = np.ascontiguousarray(d, dtype=np.float64)
    angles = np.ascontiguousarray(angles, dtype=np.float64)
    return _plan_windows(d, angles, float(far), float(near), float(theta_v),
                         twin_params(p, previous, may_widen, keep_wide))


# ----------------------------------------------------------------------------- areas


@njit(cache=True)
def _wrap(a: float) -> float:
    """areas.wrap: ``(a + pi) % 2 pi - pi``."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _flip_short(starts: IntArray, lengths: IntArray, values: IntArray, m: int, n: int, value: int,
                min_len: int) -> tuple[IntArray, IntArray, IntArray, int]:
    """areas._flip_short on the first ``m`` entries of run arrays."""
    if m < 2:
        return starts, lengths, values, m
    out_s = np.empty(m, dtype=np.int64)
    out_l = np.empty(m, dtype=np.int64)
    out_v = np.empty(m, dtype=np.int64)
    c = 0
    for k in range(m):
        v = 1 - values[k] if (values[k] == value and lengths[k] < min_len) else values[k]
        if c > 0 and out_v[c - 1] == v:
            out_l[c - 1] += lengths[k]
        else:
            out_s[c] = starts[k]
            out_l[c] = lengths[k]
            out_v[c] = v
            c += 1
    if c > 1 and out_v[0] == out_v[c - 1]:  # the circle closes: the last run joins the first
        out_s[0] = out_s[c - 1]
        out_l[0] += out_l[c - 1]
        c -= 1
    if c == 1:
        out_s[0] = 0
        out_l[0] = n
    return out_s, out_l, out_v, c


@njit(cache=True)
def _classify(d: Array, distance: float, min_free_run: int, min_blocked_run: int,
              mask: BoolArray) -> tuple[IntArray, IntArray, IntArray, int]:
    """areas.classify: the merged runs (starts, lengths, blocked 0/1, count) of the lines
    blocked nearer than ``distance``; fills ``mask`` (N,)."""
    n = d.shape[0]
    starts = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        if (d[i] < distance) != (d[i - 1] < distance):  # i - 1 = -1: line N - 1
            starts[m] = i
            m += 1
    lengths = np.empty(max(m, 1), dtype=np.int64)
    values = np.empty(max(m, 1), dtype=np.int64)
    if m == 0:
        starts[0] = 0
        lengths[0] = n
        values[0] = 1 if d[0] < distance else 0
        m = 1
    else:
        for k in range(m):
            lengths[k] = (starts[k + 1] if k + 1 < m else starts[0] + n) - starts[k]
            values[k] = 1 if d[starts[k]] < distance else 0
    s1, l1, v1, m1 = _flip_short(starts, lengths, values, m, n, 1, min_blocked_run)
    s2, l2, v2, m2 = _flip_short(s1, l1, v1, m1, n, 0, min_free_run)
    for k in range(m2):
        for t in range(l2[k]):
            mask[(s2[k] + t) % n] = v2[k] == 1
    return s2, l2, v2, m2


@njit(cache=True)
def _deflection(d: float, angle: float, r: float, rule: int) -> tuple[float, float]:
    """areas.deflection_angles of one line: (clockwise, counter-clockwise) rad."""
    if rule == 0:  # atan: Eq. 14
        a = math.atan(r / d) if d > 0.0 else 0.5 * math.pi
        return a, a
    if rule == 1:  # asin: the team's
        a = math.asin(min(r / d, 1.0)) if d > 0.0 else 0.5 * math.pi
        return a, a
    # square: areas.square_cones
    c, s = math.cos(angle), math.sin(angle)
    hi = -np.inf
    lo = np.inf
    for qx, qy in ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)):
        rel = math.atan2(-(c * r * qy - s * r * qx), d - (c * r * qx + s * r * qy))
        hi = max(hi, rel)
        lo = min(lo, rel)
    floor = 0.5 * math.pi if d * max(abs(c), abs(s)) <= r else 0.0
    return max(min(hi, 0.5 * math.pi), floor), max(min(-lo, 0.5 * math.pi), floor)


@njit(cache=True)
def _window_geometry(d: Array, distance: float, starts: IntArray, lengths: IntArray, values: IntArray, m: int,
                     angle0: float, res: float, q: TwinParams, geo: Array) -> None:
    """areas.window_geometry: row k of ``geo`` (m, 11) for each bounded free run k: lo, hi, width,
    has chord (0/1), the chord (a_r, d_r, a_l, d_l), the right binding line (angle, distance),
    the left one (angle, distance) in columns 9-12 (angles relative to the run's first line)."""
    n = d.shape[0]
    if m == 1:
        return
    for k in range(m):
        if values[k] != 0:
            continue
        start, length = starts[k], lengths[k]
        # areas.bounding_lines
        if m > 2:
            kr, kl = lengths[(k - 1) % m], lengths[(k + 1) % m]
        else:
            kr = lengths[(k + 1) % m] // 2
            kl = max(1, lengths[(k + 1) % m] - kr)
        kr = max(1, min(q.chord_lines, kr))
        kl = max(1, min(q.chord_lines, kl))
        a_s = angle0 + start * res
        # areas.area_geometry
        lo, ir = -np.inf, 1
        for i in range(1, kr + 1):
            dr = min(d[(start - i) % n], distance)
            cw, _ = _deflection(dr, a_s - i * res, q.r, q.rule)
            v = -i * res + cw
            if v > lo:
                lo, ir = v, i
        hi, il = np.inf, 0
        for j in range(kl):
            dl = min(d[(start + length + j) % n], distance)
            _, ccw = _deflection(dl, a_s + (length + j) * res, q.r, q.rule)
            v = (length + j) * res - ccw
            if v < hi:
                hi, il = v, j
        if lo > hi:  # wide enough by Eq. 11 but both edges bind
            d_ir, d_il = min(d[(start - ir) % n], distance), min(d[(start + length + il) % n], distance)
            if q.crossed == 1 and d_ir != d_il:  # clear the nearer obstacle
                lo = hi = lo if d_ir < d_il else hi
            elif q.crossed == 2:  # nearer the nearer obstacle's bound, by the distances
                lo = hi = (lo * d_il + hi * d_ir) / (d_il + d_ir)
            else:  # pass through the middle
                lo = hi = 0.5 * (lo + hi)
        geo[k, 0], geo[k, 1] = lo, hi
        if (length + 1) * res > math.pi:  # never narrow
            geo[k, 2], geo[k, 3] = np.inf, 0.0
        else:  # areas.chord_width
            best, bi, bj = np.inf, 1, 0
            for i in range(1, kr + 1):
                dr = min(d[(start - i) % n], distance)
                for j in range(kl):
                    dl = min(d[(start + length + j) % n], distance)
                    d2 = dr ** 2 + dl ** 2 - 2.0 * dr * dl * math.cos((length + j) * res - (-i * res))
                    if d2 < best:
                        best, bi, bj = d2, i, j
            geo[k, 2], geo[k, 3] = math.sqrt(max(best, 0.0)), 1.0
            geo[k, 4], geo[k, 5] = -bi * res, min(d[(start - bi) % n], distance)
            geo[k, 6], geo[k, 7] = (length + bj) * res, min(d[(start + length + bj) % n], distance)
        geo[k, 8], geo[k, 9] = -ir * res, min(d[(start - ir) % n], distance)
        geo[k, 10], geo[k, 11] = (length + il) * res, min(d[(start + length + il) % n], distance)


@njit(cache=True)
def _area_heading(k: int, start: int, length: int, a_s: float, res: float, center: float, half: float,
                  target: float, bounded: bool, geo: Array, heading_team: bool, required_width: float,
                  ai: IntArray, af: Array, row: int) -> bool:
    """areas.area_heading of free run ``k`` into row ``row`` of ``ai`` (start, n_lines,
    wide_enough, deflected) and ``af`` (first_angle, last_angle, width, lo, hi, heading, cost,
    bind_angle, bind_distance, chord x4); False when the area misses the sector."""
    mid = 0.5 * (length - 1) * res
    c_rel = _wrap(center - a_s - mid) + mid
    t_rel = _wrap(target - a_s - mid) + mid
    if not bounded:
        lo_s, hi_s = c_rel - half, c_rel + half
    else:
        lo_s, hi_s = max(0.0, c_rel - half), min((length - 1) * res, c_rel + half)
    if lo_s > hi_s + 1e-12:
        return False
    if not bounded:
        lo, hi, width = c_rel - half, c_rel + half, np.inf
    else:
        lo, hi, width = geo[k, 0], geo[k, 1], geo[k, 2]
    lo_w, hi_w = max(lo, c_rel - half), min(hi, c_rel + half)
    feasible = lo_w <= hi_w
    if heading_team and bounded:
        h_rel = 0.5 * (lo_w + hi_w) if feasible else 0.5 * (lo + hi)
    else:
        h_rel = min(max(t_rel, lo_w), hi_w) if feasible else 0.5 * (lo + hi)
    deflected = False
    bind_angle, bind_distance = np.nan, np.inf
    for c in range(4):
        af[row, 9 + c] = np.nan
    if bounded:
        if feasible and t_rel > hi_w and hi_w == hi:  # Eq. 14, first case: the left obstacle
            deflected, bind_angle, bind_distance = True, geo[k, 10], geo[k, 11]
        elif feasible and t_rel < lo_w and lo_w == lo:  # first case: the right obstacle
            deflected, bind_angle, bind_distance = True, geo[k, 8], geo[k, 9]
        elif abs(geo[k, 10] - t_rel) <= abs(t_rel - geo[k, 8]):  # second case: the closest line
            bind_angle, bind_distance = geo[k, 10], geo[k, 11]
        else:
            bind_angle, bind_distance = geo[k, 8], geo[k, 9]
        bind_angle = _wrap(a_s + bind_angle)
        if geo[k, 3] == 1.0:
            af[row, 9] = geo[k, 5] * math.cos(a_s + geo[k, 4])
            af[row, 10] = geo[k, 5] * math.sin(a_s + geo[k, 4])
            af[row, 11] = geo[k, 7] * math.cos(a_s + geo[k, 6])
            af[row, 12] = geo[k, 7] * math.sin(a_s + geo[k, 6])
    ai[row, 0] = start
    ai[row, 1] = length
    ai[row, 2] = 1 if (feasible and width >= required_width) else 0
    ai[row, 3] = 1 if deflected else 0
    af[row, 0] = _wrap(a_s)
    af[row, 1] = _wrap(a_s + (length - 1) * res)
    af[row, 2] = width
    af[row, 3] = _wrap(a_s + lo_w) if np.isfinite(lo_w) else lo_w
    af[row, 4] = _wrap(a_s + hi_w) if np.isfinite(hi_w) else hi_w
    af[row, 5] = _wrap(a_s + h_rel)
    af[row, 6] = abs(h_rel - t_rel)
    af[row, 7] = bind_angle
    af[row, 8] = bind_distance
    return True


# ----------------------------------------------------------------------------- windows


@njit(cache=True)
def _look(starts: IntArray, lengths: IntArray, values: IntArray, m: int, geo: Array, angle0: float, res: float,
          center: float, half: float, has_prev: bool, prev: float, q: TwinParams, ai: IntArray, af: Array,
          row0: int) -> tuple[int, int]:
    """One look of one window (windows.plan_windows' ``look``): areas.free_areas from row
    ``row0``, then windows.choose_area. Returns (number of areas, chosen or -1)."""
    count = 0
    for k in range(m):
        if values[k] != 0:
            continue
        if _area_heading(k, starts[k], lengths[k], angle0 + starts[k] * res, res, center, half, center, m > 1,
                         geo, q.heading_team, q.required_width, ai, af, row0 + count):
            count += 1
    best, best_score = -1, 0.0
    for i in range(count):  # windows.choose_area
        row = row0 + i
        if ai[row, 2] == 0:
            continue
        score = -ai[row, 1] * res if q.choice_team else af[row, 6]
        if best < 0 or score < best_score:
            best, best_score = i, score
    if best < 0 or not has_prev:
        return count, best
    for i in range(count):
        row = row0 + i
        if ai[row, 2] == 0:
            continue
        score = -ai[row, 1] * res if q.choice_team else af[row, 6]
        holds = (prev - af[row, 0] + 0.5 * res) % (2.0 * math.pi) <= ai[row, 1] * res  # windows.holds
        if holds and score <= best_score + q.hysteresis:
            return count, i
    return count, best


@njit(cache=True)
def _plan_windows(d: Array, angles: Array, far: float, near: float, theta_v: float, q: TwinParams) -> TwinWindows:
    """windows.plan_windows (the readable form) compiled."""
    n = d.shape[0]
    angle0 = angles[0]
    res = 2.0 * math.pi / n
    blocked = np.zeros((2, n), dtype=np.bool_)
    s1, l1, v1, m1 = _classify(d, far, q.min_free_run, q.min_blocked_run, blocked[0])
    s2, l2, v2, m2 = _classify(d, near, q.min_free_run, q.min_blocked_run, blocked[1])
    geo1 = np.empty((m1, 12))
    geo2 = np.empty((m2, 12))
    _window_geometry(d, far, s1, l1, v1, m1, angle0, res, q, geo1)
    _window_geometry(d, near, s2, l2, v2, m2, angle0, res, q, geo2)
    cap = m1 + 2 * m2 + 2
    ai = np.zeros((cap, 4), dtype=np.int64)
    af = np.zeros((cap, 13))
    half1 = q.far_half_sector
    n1, c1 = _look(s1, l1, v1, m1, geo1, angle0, res, theta_v, half1, q.has_prev1, q.prev1, q, ai, af, 0)
    widened = False
    narrow_found = c1 >= 0
    if q.far_wide_half_sector > q.far_half_sector and (q.keep_wide or (not narrow_found and q.may_widen)):
        half1, widened = q.far_wide_half_sector, True
        n1, c1 = _look(s1, l1, v1, m1, geo1, angle0, res, theta_v, half1, q.has_prev1, q.prev1, q, ai, af, 0)
    h1 = af[c1, 5] if c1 >= 0 else theta_v
    n2, c2 = _look(s2, l2, v2, m2, geo2, angle0, res, h1, q.near_half_sector, q.has_prev2, q.prev2, q, ai, af, n1)
    h2 = af[n1 + c2, 5] if c2 >= 0 else h1
    heading = h2
    fell_back = c2 < 0
    if fell_back:  # the widest free area of the whole circle
        row0 = n1 + n2
        count, _ = _look(s2, l2, v2, m2, geo2, angle0, res, h1, math.pi, False, 0.0, q, ai, af, row0)
        heading = h1
        if count > 0:
            best = row0
            for r in range(row0 + 1, row0 + count):  # max by (width, or 1e9 when unbounded; -cost)
                wb = af[best, 2] if np.isfinite(af[best, 2]) else 1e9
                wr = af[r, 2] if np.isfinite(af[r, 2]) else 1e9
                if wr > wb or (wr == wb and af[r, 6] < af[best, 6]):
                    best = r
            heading = af[best, 5]
    # windows.ahead_nearest
    ahead, k_line, gap_best = np.inf, 0, np.inf
    for i in range(n):
        gap = abs((angles[i] - heading + math.pi) % (2.0 * math.pi) - math.pi)
        if gap <= q.ahead_half_angle and d[i] < ahead:
            ahead = d[i]
        if gap < gap_best:
            gap_best, k_line = gap, i
    a = n1 + n2
    chord = np.empty((a, 2, 2))
    for i in range(a):
        chord[i, 0, 0], chord[i, 0, 1], chord[i, 1, 0], chord[i, 1, 1] = af[i, 9], af[i, 10], af[i, 11], af[i, 12]
    areas = TwinAreas(ai[:a, 0].copy(), ai[:a, 1].copy(), af[:a, 0].copy(), af[:a, 1].copy(), af[:a, 2].copy(),
                      chord, af[:a, 3].copy(), af[:a, 4].copy(), af[:a, 5].copy(), af[:a, 6].copy(),
                      ai[:a, 2] == 1, af[:a, 7].copy(), af[:a, 8].copy(), ai[:a, 3] == 1)
    return TwinWindows(areas, n1, c1, c2, widened, half1, h1, h2, heading, fell_back, ahead, k_line, blocked,
                       narrow_found)
