"""Compiled (numba) kernels of the IDWA's per-step geometry (:func:`omnilab.planning.idwa.area_bounds`).

One IDWA step works on a handful of free areas of up to ``2 chord_lines`` bounding lines each:
arrays far too small for numpy's per-call overhead (a microsecond or two per call, ~50 calls a
step). These kernels do the gathering, the clearance cones' clipping, the admissible-heading
bounds and Eq. 11's chord search in loops, with exactly the floating-point operations (same
operands, same order, no fast-math) of the numpy expressions they replace, so the results are
bit for bit those of the array form. :func:`window_looks` does every look of a step's two
windows (the areas meeting each sector, Eq. 14's heading clipped into them, the costs, the
choice with its hysteresis, window I widened, the fallback) with the operations of the Python
looks (:func:`omnilab.planning.idwa.plan_windows_reference`), Python's ``max``, ``min`` and float
``%`` included; :func:`square_gather` and :func:`square_looks` wrap the rest of one step of the
square rule (the tuned SPA's) into two calls around numpy's ``arctan2``. The transcendental functions
(``arctan2`` of the square rule, ``arctan`` / ``arcsin`` of the other rules, the cached cosine
and corner tables) stay in numpy: numpy's vectorised ``arctan2`` and libm's differ in the last
bit for some arguments, and the planner's decisions must not depend on which one ran. Only the
chord's two points (debug values) take a scalar ``cos`` / ``sin`` here: libm's, as :mod:`math`'s
in the Python form.

Compiled with ``cache=True`` (the machine code is kept next to this file, in ``__pycache__``),
so only the first run after a change compiles (about ten seconds for an SPA step's kernels);
every signature is fixed (float64 and int64 arrays, C-contiguous) so nothing recompiles for new
shapes. Slice assignments and several call sites of one big kernel cost seconds of compile time
each; the kernels here avoid them.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
LOOKS_HEADER = 12  # values before the areas in window_looks' output
AREA_ROW = 17  # values of one area in window_looks' output


@njit(cache=True)
def gather_lines(d: Array, dists: Array, todo: IntArray, offset: IntArray, d_rl: Array) -> None:
    """The bounding lines of A free areas, each side padded to K lines (written in place).

    ``d`` (N,) m effective ranges, ``dists`` (W,) m the windows' distances, ``todo`` (A, 6)
    rows ``(window, run index, first line s, length, kr, kl)``. Fills ``offset`` (A, 2 K),
    in lines from each area's first line: the ``kr`` lines clockwise of it (-1, -2, ...) then
    the ``kl`` counter-clockwise of it (length, length + 1, ...), each side's last line repeated
    up to K; and ``d_rl`` (A, 2 K) m their ranges capped at the window's distance (merged short
    free lines count as blocked at the window edge)."""
    n = d.shape[0]
    big_k = offset.shape[1] // 2
    for q in range(todo.shape[0]):
        dist = dists[todo[q, 0]]
        s, length, kr, kl = todo[q, 2], todo[q, 3], todo[q, 4], todo[q, 5]
        for j in range(big_k):
            o_r = -1 - min(j, kr - 1)
            o_l = length + min(j, kl - 1)
            offset[q, j] = o_r
            offset[q, big_k + j] = o_l
            v = d[(s + o_r) % n]
            d_rl[q, j] = v if v < dist else dist
            v = d[(s + o_l) % n]
            d_rl[q, big_k + j] = v if v < dist else dist


@njit(cache=True)
def gather_square_lines(d: Array, dists: Array, todo: IntArray, table: Array, k_max: int,
                        offset: IntArray, work: Array) -> None:
    """:func:`gather_lines` and the square rule's per-corner ``arctan2`` operands of those lines
    (written in place).

    ``table`` (9, N, N + 2 k_max + 1) the cached distance-free terms
    (:func:`omnilab.planning.idwa._square_table`). ``work`` (10, A, 2 K): ``work[0]`` the lines'
    ranges ``d_rl`` (m), ``work[1:5]`` the four corners' numerators, ``work[5:9]`` their
    denominators ``d + offset term`` and ``work[9]`` ``max(|cos|, |sin|)``: the operands of
    :func:`omnilab.planning.idwa._square_cones`."""
    d_rl = work[0]
    gather_lines(d, dists, todo, offset, d_rl)
    a, m = d_rl.shape
    for q in range(a):
        s = todo[q, 2]
        for j in range(m):
            col = offset[q, j] + k_max
            dq = d_rl[q, j]
            for c in range(4):
                work[1 + c, q, j] = table[c, s, col]
                work[5 + c, q, j] = dq + table[4 + c, s, col]
            work[9, q, j] = table[8, s, col]


@njit(cache=True)
def cone_edges(rel: Array, d: Array, t8: Array, r: float) -> tuple[Array, Array]:
    """The square rule's (clockwise, counter-clockwise) clearance angles (rad) from the four
    corners' angles ``rel`` (4, M) rad of M points at distance ``d`` (M,) m with
    ``t8 = max(|cos|, |sin|)`` (M,) of their lines: the widest corner on each side, clipped to
    pi/2; a point within the body (+ clearance), ``max(|d cos|, |d sin|) <= r``, gets pi/2.
    The one place of this cone math (:func:`omnilab.planning.idwa._square_cones` calls it)."""
    m = d.shape[0]
    half_pi = 0.5 * np.pi
    cw = np.empty(m)
    ccw = np.empty(m)
    for i in range(m):
        hi = rel[0, i]
        lo = rel[0, i]
        for c in range(1, 4):
            v = rel[c, i]
            if v > hi:
                hi = v
            if v < lo:
                lo = v
        floor = half_pi if d[i] * t8[i] <= r else 0.0
        a = hi if hi < half_pi else half_pi
        b = -lo if -lo < half_pi else half_pi
        cw[i] = a if a > floor else floor
        ccw[i] = b if b > floor else floor
    return cw, ccw


@njit(cache=True)
def bounds_and_chords(cw: Array, ccw: Array, offset: IntArray, d_rl: Array, todo: IntArray,
                      res: float, cos_table: Array) -> Array:
    """Per area, the admissible headings and Eq. 11's chord (angles rad relative to the area's
    first line, distances m).

    ``cw``, ``ccw`` (A, 2 K) rad the lines' clearance angles (clockwise, counter-clockwise),
    ``offset``, ``d_rl`` from :func:`gather_lines`, ``cos_table`` (k_max, N + k_max)
    :func:`omnilab.planning.idwa._chord_cosines`. Returns ``f`` (A, 11): lo (the most clockwise
    admissible heading: max over the right side's ``a + cw``), hi (min over the left side's
    ``a - ccw``), the squared width (min over the kr x kl pairs of
    ``R^2 + L^2 - 2 R L cos``), then (angle, distance) of the right binding line, the left
    binding line, and the chord's right and left lines (of equal values the first, as numpy's
    argmax / argmin)."""
    a = offset.shape[0]
    big_k = offset.shape[1] // 2
    f = np.empty((a, 11))
    for q in range(a):
        length, kr, kl = todo[q, 3], todo[q, 4], todo[q, 5]
        lo = -np.inf
        ir = 0
        hi = np.inf
        il = 0
        for j in range(big_k):
            v = offset[q, j] * res + cw[q, j]
            if j == 0 or v > lo:
                lo = v
                ir = j
            v = offset[q, big_k + j] * res - ccw[q, big_k + j]
            if j == 0 or v < hi:
                hi = v
                il = j
        best = np.inf
        kk = 0
        for i in range(big_k):
            dr = d_rl[q, i]
            row = min(i, kr - 1)
            for j in range(big_k):
                dl = d_rl[q, big_k + j]
                v = dr * dr + dl * dl - 2.0 * dr * dl * cos_table[row, length + min(j, kl - 1)]
                if (i == 0 and j == 0) or v < best:
                    best = v
                    kk = i * big_k + j
        ci = kk // big_k
        cj = kk - ci * big_k
        f[q, 0] = lo
        f[q, 1] = hi
        f[q, 2] = best
        f[q, 3] = offset[q, ir] * res
        f[q, 4] = d_rl[q, ir]
        f[q, 5] = offset[q, big_k + il] * res
        f[q, 6] = d_rl[q, big_k + il]
        f[q, 7] = offset[q, ci] * res
        f[q, 8] = d_rl[q, ci]
        f[q, 9] = offset[q, big_k + cj] * res
        f[q, 10] = d_rl[q, big_k + cj]
    return f


@njit(cache=True)
def square_bounds_and_chords(rel: Array, work: Array, offset: IntArray, todo: IntArray, r: float,
                             res: float, cos_table: Array) -> Array:
    """:func:`bounds_and_chords` of the square rule: the clearance angles from the corners'
    angles ``rel`` (4, A, 2 K) rad (``arctan2`` of :func:`gather_square_lines`'s operands in
    ``work``) by :func:`cone_edges`."""
    a, m = offset.shape
    cw, ccw = cone_edges(rel.reshape(4, a * m), work[0].reshape(a * m), work[9].reshape(a * m), r)
    return bounds_and_chords(cw.reshape(a, m), ccw.reshape(a, m), offset, work[0], todo, res, cos_table)



@njit(cache=True)
def ahead_nearest(angles: Array, d: Array, heading: float, half_angle: float) -> tuple[float, int]:
    """The nearest range (m) among the lines within ``half_angle`` (rad) of ``heading`` (rad; inf
    when none) and the index of the line nearest in angle to the heading (the first of equal
    ones). ``angles`` (N,) rad, ``d`` (N,) m; the angle gap is
    ``|((angle - heading + pi) mod 2 pi) - pi|`` as numpy's remainder computes it."""
    two_pi = 2.0 * np.pi
    nearest = np.inf
    k_best = 0
    gap_best = np.inf
    for i in range(angles.shape[0]):
        gap = abs((angles[i] - heading + np.pi) % two_pi - np.pi)
        if gap <= half_angle and d[i] < nearest:
            nearest = d[i]
        if i == 0 or gap < gap_best:
            gap_best = gap
            k_best = i
    return nearest, k_best


@njit(cache=True)
def _flip_short(starts: IntArray, lengths: IntArray, values: IntArray, m: int, n: int, value: int,
                min_len: int) -> tuple[IntArray, IntArray, IntArray, int]:
    """:func:`omnilab.planning.idwa._flip_short` on the first ``m`` entries of run arrays."""
    if m < 2:
        return starts, lengths, values, m
    vals = values[:m].copy()
    changed = False
    for k in range(m):
        if values[k] == value and lengths[k] < min_len:
            vals[k] = 1 - values[k]
            changed = True
    if not changed:
        return starts, lengths, values, m
    out_s = np.empty(m, dtype=np.int64)
    out_l = np.empty(m, dtype=np.int64)
    out_v = np.empty(m, dtype=np.int64)
    c = 0
    for k in range(m):
        if c > 0 and out_v[c - 1] == vals[k]:
            out_l[c - 1] += lengths[k]
        else:
            out_s[c] = starts[k]
            out_l[c] = lengths[k]
            out_v[c] = vals[k]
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
def merged_runs(raw: BoolArray, min_free_run: int, min_blocked_run: int) -> tuple[IntArray, BoolArray]:
    """The circular runs of each row of a (W, N) blocked mask, short runs merged as
    :func:`omnilab.planning.idwa.merge_runs` merges them (blocked runs shorter than
    ``min_blocked_run`` become free, then free runs shorter than ``min_free_run`` blocked).

    Returns ``runs`` (W + 3 R,) int64: the W run counts, then each window's runs as
    (start, length, value 0/1) triples in :func:`omnilab.planning.idwa.merge_runs`' order; and
    the (W, N) mask the merged runs describe."""
    w_n, n = raw.shape
    per_window = []
    total = 0
    mask = np.empty((w_n, n), dtype=np.bool_)
    for w in range(w_n):
        starts = np.empty(n, dtype=np.int64)
        m = 0
        for i in range(n):
            if raw[w, i] != raw[w, i - 1]:  # i - 1 = -1: line N - 1
                starts[m] = i
                m += 1
        lengths = np.empty(max(m, 1), dtype=np.int64)
        values = np.empty(max(m, 1), dtype=np.int64)
        if m == 0:
            starts[0] = 0
            lengths[0] = n
            values[0] = 1 if raw[w, 0] else 0
            m = 1
        else:
            for k in range(m):
                lengths[k] = (starts[k + 1] if k + 1 < m else starts[0] + n) - starts[k]
                values[k] = 1 if raw[w, starts[k]] else 0
        s1, l1, v1, m1 = _flip_short(starts, lengths, values, m, n, 1, min_blocked_run)
        s2, l2, v2, m2 = _flip_short(s1, l1, v1, m1, n, 0, min_free_run)
        for k in range(m2):
            for t in range(l2[k]):
                mask[w, (s2[k] + t) % n] = v2[k] == 1
        per_window.append((s2, l2, v2, m2))
        total += m2
    runs = np.empty(w_n + 3 * total, dtype=np.int64)
    pos = w_n
    for w in range(w_n):
        s2, l2, v2, m2 = per_window[w]
        runs[w] = m2
        for k in range(m2):
            runs[pos] = s2[k]
            runs[pos + 1] = l2[k]
            runs[pos + 2] = v2[k]
            pos += 3
    return runs, mask


@njit(cache=True)
def area_todo(runs: IntArray, w_n: int, chord_lines: int) -> IntArray:
    """The bounded free areas of the ``w_n`` windows of :func:`merged_runs`' ``runs``: (A, 6) rows
    ``(window, run index, first line s, length, kr, kl)`` in window then run order, as
    :func:`omnilab.planning.idwa.area_bounds` lists them (``kr``, ``kl`` the lines of the right and
    left bounding obstacles taken into Eq. 11, at most ``chord_lines``). A window with one run
    (nothing blocked, or nothing free) has none."""
    total = 0
    for w in range(w_n):
        total += runs[w]
    todo = np.empty((total, 6), dtype=np.int64)  # at most one row per run
    q = 0
    pos = w_n
    for w in range(w_n):
        m = runs[w]
        if m > 1:
            for k in range(m):
                if runs[pos + 3 * k + 2] != 0:
                    continue
                len_prev = runs[pos + 3 * ((k - 1 + m) % m) + 1]
                len_next = runs[pos + 3 * ((k + 1) % m) + 1]
                kb = len_prev if m > 2 else len_next // 2
                kb_l = len_next if m > 2 else max(1, len_next - kb)
                todo[q, 0] = w
                todo[q, 1] = k
                todo[q, 2] = runs[pos + 3 * k]
                todo[q, 3] = runs[pos + 3 * k + 1]
                todo[q, 4] = max(1, min(chord_lines, kb))
                todo[q, 5] = max(1, min(chord_lines, kb_l))
                q += 1
        pos += 3 * m
    return todo[:q].copy()


@njit(cache=True)
def _pmax(a: float, b: float) -> float:
    """Python's ``max(a, b)`` on floats (the first unless the second is greater)."""
    return b if b > a else a


@njit(cache=True)
def _pmin(a: float, b: float) -> float:
    """Python's ``min(a, b)`` on floats (the first unless the second is smaller)."""
    return b if b < a else a


@njit(cache=True)
def _wrap(a: float) -> float:
    """:func:`omnilab.planning.idwa._wrap`: ``(a + pi) % 2 pi - pi`` with Python's float modulo."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@njit(cache=True)
def _look(runs: IntArray, pos: int, m: int, row_of: IntArray, f: Array, todo: IntArray, n: int, angle0: float,
          res: float, center: float, half_sector: float, target: float, has_prev: bool, previous: float,
          hysteresis: float, required_width: float, heading_team: bool, choice_team: bool,
          area_i: IntArray, area_f: Array, row0: int) -> tuple[int, int]:
    """One look of one window: :func:`omnilab.planning.idwa.free_areas` (the areas meeting the
    sector, :func:`omnilab.planning.idwa._area_record` each) then
    :func:`omnilab.planning.idwa.choose_area`, with the same floating-point operations. Writes
    the areas from row ``row0`` of ``area_i`` (start, n_lines, wide_enough, deflected) and
    ``area_f`` (first_angle, last_angle, width, lo, hi, heading, cost, bind_angle,
    bind_distance, then the chord's (2, 2) points, NaN when unbounded); returns (number of
    areas, chosen index or -1)."""
    nan = np.nan
    inf = np.inf
    count = 0
    for k in range(m):
        if runs[pos + 3 * k + 2] != 0:
            continue
        s = runs[pos + 3 * k]
        length = runs[pos + 3 * k + 1]
        a_s = angle0 + s * res
        mid = 0.5 * (length - 1) * res
        c_rel = _wrap(center - a_s - mid) + mid
        t_rel = _wrap(target - a_s - mid) + mid
        if length == n:
            lo_s, hi_s = c_rel - half_sector, c_rel + half_sector
        else:
            lo_s, hi_s = _pmax(0.0, c_rel - half_sector), _pmin((length - 1) * res, c_rel + half_sector)
        if lo_s > hi_s + 1e-12:
            continue
        row = row0 + count
        if m == 1:  # nothing blocked anywhere: one unbounded area
            bounded = False
            lo, hi, width = c_rel - half_sector, c_rel + half_sector, inf
            for c in range(4):
                area_f[row, 9 + c] = nan
            b_lo_a = b_lo_d = b_hi_a = b_hi_d = nan
        else:
            bounded = True
            q = row_of[k]
            lo, hi = f[q, 0], f[q, 1]
            if lo > hi:  # wide enough by Eq. 11 but both edges bind: pass through the middle
                lo = hi = 0.5 * (lo + hi)
            if (length + 1) * res > np.pi:  # the chord would pass behind the robot: never narrow
                width = inf
                for c in range(4):
                    area_f[row, 9 + c] = nan
            else:
                width = np.sqrt(_pmax(f[q, 2], 0.0))
                ar, dri, al, dlj = a_s + f[q, 7], f[q, 8], a_s + f[q, 9], f[q, 10]
                area_f[row, 9] = dri * np.cos(ar)
                area_f[row, 10] = dri * np.sin(ar)
                area_f[row, 11] = dlj * np.cos(al)
                area_f[row, 12] = dlj * np.sin(al)
            b_lo_a, b_lo_d = a_s + f[q, 3], f[q, 4]
            b_hi_a, b_hi_d = a_s + f[q, 5], f[q, 6]
        # _area_record
        lo_w, hi_w = _pmax(lo, c_rel - half_sector), _pmin(hi, c_rel + half_sector)
        feasible = lo_w <= hi_w
        if heading_team and not (np.isinf(lo) or np.isinf(hi)):
            h_rel = 0.5 * (lo_w + hi_w) if feasible else 0.5 * (lo + hi)
        else:
            h_rel = _pmin(_pmax(t_rel, lo_w), hi_w) if feasible else 0.5 * (lo + hi)
        deflected = False
        bind_angle, bind_distance = nan, inf
        if bounded:
            if feasible and t_rel > hi_w and hi_w == hi:  # Eq. 14, first case, left obstacle
                deflected, bind_angle, bind_distance = True, b_hi_a, b_hi_d
            elif feasible and t_rel < lo_w and lo_w == lo:  # first case, right obstacle
                deflected, bind_angle, bind_distance = True, b_lo_a, b_lo_d
            else:  # second case: theta_V clears; report the obstacle line closest to it
                gl, gr = abs(b_hi_a - (a_s + t_rel)), abs((a_s + t_rel) - b_lo_a)
                if gl <= gr:
                    bind_angle, bind_distance = b_hi_a, b_hi_d
                else:
                    bind_angle, bind_distance = b_lo_a, b_lo_d
        area_i[row, 0] = s
        area_i[row, 1] = length
        area_i[row, 2] = 1 if (feasible and width >= required_width) else 0
        area_i[row, 3] = 1 if deflected else 0
        area_f[row, 0] = _wrap(a_s)
        area_f[row, 1] = _wrap(a_s + (length - 1) * res)
        area_f[row, 2] = width
        area_f[row, 3] = _wrap(a_s + lo_w) if np.isfinite(lo_w) else lo_w
        area_f[row, 4] = _wrap(a_s + hi_w) if np.isfinite(hi_w) else hi_w
        area_f[row, 5] = _wrap(a_s + h_rel)
        area_f[row, 6] = abs(h_rel - t_rel)
        area_f[row, 7] = _wrap(bind_angle) if np.isfinite(bind_angle) else bind_angle
        area_f[row, 8] = bind_distance
        count += 1
        if m == 1:
            break
    # choose_area
    best = -1
    best_score = 0.0
    for i in range(count):
        row = row0 + i
        if area_i[row, 2] == 0:
            continue
        score = -area_i[row, 1] * res if choice_team else area_f[row, 6]
        if best < 0 or score < best_score:
            best, best_score = i, score
    if best < 0 or not has_prev:
        return count, best
    for i in range(count):
        row = row0 + i
        if area_i[row, 2] == 0:
            continue
        score = -area_i[row, 1] * res if choice_team else area_f[row, 6]
        rel = (previous - area_f[row, 0] + 0.5 * res) % (2.0 * np.pi)
        if rel <= area_i[row, 1] * res and score <= best_score + hysteresis:
            return count, i
    return count, best


@njit(cache=True)
def window_looks(runs: IntArray, todo: IntArray, f: Array, n: int, angle0: float, res: float, theta_v: float,
                 has_prev1: bool, prev1: float, has_prev2: bool, prev2: float, half1: float, half1_wide: float,
                 half2: float, hysteresis: float, required_width: float, heading_team: bool,
                 choice_team: bool, angles: Array, d: Array, ahead_half_angle: float) -> Array:
    """Every look of one IDWA step's two windows (:func:`omnilab.planning.idwa.idwa_plan`): window
    I (runs of window 0) around ``theta_v`` over ``half1``, widened to ``half1_wide`` when it
    chose nothing (and ``half1_wide > half1``); window II (window 1) around window I's heading
    over ``half2``; when window II chose nothing, the fallback look over pi (no hysteresis) and
    its widest area. ``todo``, ``f`` the bounded areas of both windows (:func:`area_todo`, then
    :func:`bounds_and_chords` or :func:`square_bounds_and_chords`: the raw rows, before
    :func:`omnilab.planning.idwa.area_bounds`' post-processing, which is done here). Angles rad,
    robot frame.

    Then :func:`ahead_nearest` of the final heading on the lines ``angles`` (N,) rad, ranges
    ``d`` (N,) m. Returns one float array (small integers are exact in it): a header of
    :data:`LOOKS_HEADER` values (areas of I, areas of II, chosen in I, chosen in II, I widened,
    fallback taken, I's heading, I's half sector, II's heading, the final heading theta_Vnew,
    the nearest range ahead, the line nearest the heading), then window I's final look's
    areas and window II's, :data:`AREA_ROW` values each (start, n_lines, wide_enough,
    deflected, then :func:`_look`'s 13 floats)."""
    w_n = 2
    m1 = runs[0]
    m2 = runs[1]
    pos1 = w_n
    pos2 = w_n + 3 * m1
    row_of1 = np.empty(m1, dtype=np.int64)  # the todo row of each run (-1: none)
    row_of2 = np.empty(m2, dtype=np.int64)
    for k in range(m1):
        row_of1[k] = -1
    for k in range(m2):
        row_of2[k] = -1
    for q in range(todo.shape[0]):
        if todo[q, 0] == 0:
            row_of1[todo[q, 1]] = q
        else:
            row_of2[todo[q, 1]] = q
    cap = 2 * m1 + 2 * m2 + 2
    area_i = np.empty((cap, 4), dtype=np.int64)  # every row _look reports is written in full
    area_f = np.empty((cap, 13))
    widened = 0
    fell_back = 0
    n1 = c1 = n2 = c2 = 0
    half = half1
    h1 = h2 = heading = theta_v
    # The looks in order, through one call site of _look (one copy of its code to compile):
    # 0 window I, 1 window I widened, 2 window II, 3 the fallback over pi.
    for look in range(4):
        if look == 1 and not (c1 < 0 and half1_wide > half1):
            continue
        if look == 3 and c2 >= 0:
            break
        first = look < 2
        pos, m, row_of = (pos1, m1, row_of1) if first else (pos2, m2, row_of2)
        center = theta_v if first else h1
        hs = half1 if look == 0 else (half1_wide if look == 1 else (half2 if look == 2 else np.pi))
        has_prev = (has_prev1 if first else has_prev2) and look < 3
        prev = prev1 if first else prev2
        row0 = 0 if first else (n1 if look == 2 else n1 + n2)
        count, chosen = _look(runs, pos, m, row_of, f, todo, n, angle0, res, center, hs, center, has_prev, prev,
                              hysteresis, required_width, heading_team, choice_team, area_i, area_f, row0)
        if first:
            n1, c1 = count, chosen
            if look == 1:
                half = half1_wide
                widened = 1
            h1 = area_f[c1, 5] if c1 >= 0 else theta_v
        elif look == 2:
            n2, c2 = count, chosen
            h2 = area_f[n1 + c2, 5] if c2 >= 0 else h1
            heading = h2
        else:
            fell_back = 1
            heading = h1
            if count > 0:  # the widest area: max by (width, or 1e9 when unbounded; -cost), the first of equals
                best = row0
                for r in range(row0 + 1, row0 + count):
                    wb = area_f[best, 2] if np.isfinite(area_f[best, 2]) else 1e9
                    wr = area_f[r, 2] if np.isfinite(area_f[r, 2]) else 1e9
                    if wr != wb:
                        better = wr > wb
                    else:
                        better = -area_f[r, 6] > -area_f[best, 6]
                    if better:
                        best = r
                heading = area_f[best, 5]
    ahead, k_line = ahead_nearest(angles, d, heading, ahead_half_angle)
    out = np.empty(LOOKS_HEADER + AREA_ROW * (n1 + n2))
    out[0] = n1
    out[1] = n2
    out[2] = c1
    out[3] = c2
    out[4] = widened
    out[5] = fell_back
    out[6] = h1
    out[7] = half
    out[8] = h2
    out[9] = heading
    out[10] = ahead
    out[11] = k_line
    for q in range(n1 + n2):
        base = LOOKS_HEADER + AREA_ROW * q
        for c in range(4):
            out[base + c] = area_i[q, c]
        for c in range(13):
            out[base + 4 + c] = area_f[q, c]
    return out


@njit(cache=True)
def square_gather(d: Array, dists: Array, runs: IntArray, chord_lines: int,
                  table: Array) -> tuple[IntArray, Array]:
    """The square rule's lines of one step's bounded areas in one call: :func:`area_todo` of the
    windows' :func:`merged_runs` ``runs`` (windows at ``dists`` (W,) m), then
    :func:`gather_square_lines` (``table`` with ``k_max = chord_lines``).

    Returns (state, work (10, A, 2 K)): ``state`` packs the runs (R values), the (A, 6) todo
    rows and the (A, 2 K) line offsets as ``(R, A, 2 K, runs..., todo..., offset...)`` (one
    array to box instead of three); numpy's ``arctan2`` of ``work[1:5], work[5:9]`` then goes to
    :func:`square_looks` with ``state`` and ``work``. (:func:`merged_runs` stays a call of its
    own: compiled into this kernel it would be optimised again, seconds more of compile time.)"""
    w_n = dists.shape[0]
    todo = area_todo(runs, w_n, chord_lines)
    a = todo.shape[0]
    big_k = 1
    for q in range(a):
        if todo[q, 4] > big_k:
            big_k = todo[q, 4]
        if todo[q, 5] > big_k:
            big_k = todo[q, 5]
    r_n = runs.shape[0]
    head = 3 + r_n + 6 * a
    state = np.empty(head + 2 * big_k * a, dtype=np.int64)
    state[0] = r_n
    state[1] = a
    state[2] = 2 * big_k
    for i in range(r_n):  # element loops: slice assignment costs seconds of compile time
        state[3 + i] = runs[i]
    for q in range(a):
        for c in range(6):
            state[3 + r_n + 6 * q + c] = todo[q, c]
    offset = np.empty((a, 2 * big_k), dtype=np.int64)
    work = np.empty((10, a, 2 * big_k))
    if a:
        gather_square_lines(d, dists, todo, table, chord_lines, offset, work)
        for q in range(a):
            for j in range(2 * big_k):
                state[head + 2 * big_k * q + j] = offset[q, j]
    return state, work


@njit(cache=True)
def square_looks(rel: Array, work: Array, state: IntArray, r: float, res: float, cos_table: Array, n: int,
                 angle0: float, theta_v: float, has_prev1: bool, prev1: float, has_prev2: bool, prev2: float,
                 half1: float, half1_wide: float, half2: float, hysteresis: float, required_width: float,
                 heading_team: bool, choice_team: bool, angles: Array, d: Array, ahead_half_angle: float) -> Array:
    """The square rule's second half: :func:`square_bounds_and_chords` of :func:`square_gather`'s
    areas (``rel`` (4, A, 2 K) rad numpy's ``arctan2`` of its operands, ``state`` its packed runs,
    todo rows and offsets), then :func:`window_looks`."""
    r_n, a, m = state[0], state[1], state[2]
    runs = state[3:3 + r_n]
    todo = state[3 + r_n:3 + r_n + 6 * a].reshape((a, 6))
    offset = state[3 + r_n + 6 * a:3 + r_n + 6 * a + a * m].reshape((a, m))
    if a:
        f = square_bounds_and_chords(rel, work, offset, todo, r, res, cos_table)
    else:
        f = np.empty((0, 11))
    return window_looks(runs, todo, f, n, angle0, res, theta_v, has_prev1, prev1, has_prev2, prev2, half1,
                        half1_wide, half2, hysteresis, required_width, heading_team, choice_team, angles, d,
                        ahead_half_angle)
