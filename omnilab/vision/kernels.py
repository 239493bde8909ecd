"""The vision stage's compiled per-frame pass (numba): only the scan-line pixels and the blobs they
touch are looked at.

The scans need, for each scan line, the first line pixel that is black, may carry a hit, and lies
in a blob of more than ``min_blob_px`` pixels; and the first red pixel for the boundary scan. The
readable form (:mod:`omnilab.vision.stage` with ``filter="label"``) thresholds the whole region of
interest, labels every blob of it (OpenCV) and reads the lines off the labels. The compiled form
here gives the same pixels with a fraction of the work:

- :func:`line_pass` walks each line's pixels once: their HSV (OpenCV's integer formula, bit for
  bit: :func:`hsv_of`), the frame-health counts and the floor's V histogram (per ring of radius)
  on the free pixels, and each line's first red boundary pixel; then the body's samples' V
  histogram, whose percentile is the frame's black level with a self-mask ("levels" exposure).
- :func:`obstacle_pass` walks each line again, judging each pixel black or not where it is read
  (:func:`is_black`, the one per-pixel obstacle predicate; a pixel of the robot's mount counts as
  black where both its sides are, :func:`omnilab.vision.stage.mount_bridges`), and for a black pixel that may
  carry a hit it runs the paper's breadth-first search from that pixel, stopped as soon as the blob
  has more than ``min_blob_px`` pixels (and, with a seed region, a seeded pixel): the blob is
  kept, whatever else it holds. A search that runs out of pixels first has found the whole blob:
  too small. Every pixel a search reaches is remembered as kept or too small, so a blob is searched
  once however many lines cross it, and a search that reaches a kept pixel stops there (it is the
  same blob). The keep decision is the labelling's exactly (same 8-connectivity, same region, same
  size rule), without labelling what no line reads (tests/test_vision_kernels.py checks it against
  the literal BFS and the labelling).

- :func:`scan_pass` turns each line's first hit into the scan: its range and image point
  (:func:`first_ranges`), the sub-pixel edge (:func:`edge_pass`), the estimate behind the mount
  (:func:`mount_pass`), and nothing known along the lines without usable floor; with
  :func:`levels_pass` (the frame's black level with a self-mask) it keeps the self-mask's extra
  rules in compiled code, one call each.

A change of the obstacle rule goes into :func:`is_black` and its full-image form,
:func:`omnilab.vision.stage.obstacle_roi_mask` (what ``filter="label"`` and the lazy masks use; the tests
compare the two paths' scans and masks), with the rule's choice per frame in
:func:`omnilab.vision.stage.black_level`; the rule's modes are
:data:`RULE_VALUE` (V at most a level per ring of radius), :data:`RULE_VALUE_SAT` (and S at most
``s_max``) and :data:`RULE_MASK` (a mask computed beforehand on the whole region: the team's
adaptive grey level, whose threshold is a mean over the whole region anyway).

Compiled with ``cache=True`` (kept in ``__pycache__``): the first run after a change compiles for a
few seconds (:func:`omnilab.notebook.warm_up` says so), later runs load the machine code. The
arguments have fixed types (per-geometry tables read-only, per-frame arrays writable), so nothing
recompiles for a new frame or calibration.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

RULE_VALUE, RULE_VALUE_SAT, RULE_MASK = 0, 1, 2  # is_black's modes
# a pixel's 3 x 3 neighbourhood, itself first (row and column offsets)
NEIGHBOUR_ROW = np.array([0, -1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)
NEIGHBOUR_COL = np.array([0, -1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)
NEIGHBOUR_ROW.setflags(write=False)
NEIGHBOUR_COL.setflags(write=False)

# OpenCV's 8-bit BGR -> HSV (COLOR_BGR2HSV_FULL) in integers: S = diff * (255 / V) and
# H = delta * (256 / (6 diff)) with the divisions as 12-bit fixed-point tables, rounded.
HSV_SHIFT = 12
_I = np.arange(1, 256, dtype=np.float64)
S_DIV = np.concatenate([[0], np.rint((255 << HSV_SHIFT) / _I)]).astype(np.int64)
H_DIV = np.concatenate([[0], np.rint((256 << HSV_SHIFT) / (6.0 * _I))]).astype(np.int64)
S_DIV.setflags(write=False)
H_DIV.setflags(write=False)
del _I


@njit(cache=True, nogil=True)
def saturation_of(v: int, vmin: int) -> int:
    """HSV's S of a pixel with V = ``v`` = max(B, G, R) and ``vmin`` = min(B, G, R), as OpenCV."""
    return ((v - vmin) * S_DIV[v] + (1 << (HSV_SHIFT - 1))) >> HSV_SHIFT


@njit(cache=True, nogil=True)
def hue_of(b: int, g: int, r: int, v: int, vmin: int) -> int:
    """HSV's H (codes of 360/256 degrees) of a pixel, V = ``v``, min(B, G, R) = ``vmin``, as OpenCV."""
    diff = v - vmin
    if v == r:
        h = g - b
    elif v == g:
        h = b - r + 2 * diff
    else:
        h = r - g + 4 * diff
    h = (h * H_DIV[diff] + (1 << (HSV_SHIFT - 1))) >> HSV_SHIFT
    if h < 0:
        h += 256
    return min(h, 255)


@njit(cache=True, nogil=True)
def hsv_of(b: int, g: int, r: int) -> tuple[int, int, int]:
    """(H, S, V) of one BGR pixel, exactly as ``cv2.cvtColor(..., COLOR_BGR2HSV_FULL)`` (hue in
    codes of 360/256 degrees; checked on all 2^24 colours by the tests)."""
    v, vmin = max(b, g, r), min(b, g, r)
    return hue_of(b, g, r, v, vmin), saturation_of(v, vmin), v


@njit(cache=True, nogil=True)
def is_black(b: int, g: int, r: int, in_region: int, level: int, masked: int, rule: int, s_max: int) -> bool:
    """THE obstacle predicate of one ROI pixel, from what is known of it: its colour (B, G, R), whether
    it lies in the searched region (``in_region`` != 0), the black level of its ring of radius
    (``level``, one ring unless "radial" exposure) and, for :data:`RULE_MASK`, its value in the
    mask computed beforehand (``masked``). :data:`RULE_VALUE`: V = max(B, G, R) at most ``level``;
    :data:`RULE_VALUE_SAT`: and S at most ``s_max``. (Scalars only: numba keeps a call with
    array arguments in a hot loop slow.)"""
    if rule == RULE_MASK:
        return masked != 0
    if in_region == 0 or max(b, g, r) > level:
        return False
    if rule == RULE_VALUE_SAT:
        return saturation_of(max(b, g, r), min(b, g, r)) <= s_max
    return True


@njit(cache=True, nogil=True)
def grid_contrast(image: NDArray[np.uint8], step: int) -> float:
    """:func:`omnilab.vision.health.contrast_of`: the largest of the three channels' std over the
    pixels ``image[::step, ::step]`` of an (H, W, 3) uint8 image, from the channels' integer sums
    S and sums of squares Q over the n pixels as OpenCV's ``meanStdDev`` forms it: with
    m = S (1 / n), sqrt(max(Q (1 / n) - m^2, 0))."""
    s0 = s1 = s2 = q0 = q1 = q2 = 0
    n = 0
    for r in range(0, image.shape[0], step):
        for c in range(0, image.shape[1], step):
            b, g, x = np.int64(image[r, c, 0]), np.int64(image[r, c, 1]), np.int64(image[r, c, 2])
            s0 += b
            s1 += g
            s2 += x
            q0 += b * b
            q1 += g * g
            q2 += x * x
            n += 1
    scale = 1.0 / n
    m0, m1, m2 = s0 * scale, s1 * scale, s2 * scale
    return max(np.sqrt(max(q0 * scale - m0 * m0, 0.0)), np.sqrt(max(q1 * scale - m1 * m1, 0.0)),
               np.sqrt(max(q2 * scale - m2 * m2, 0.0)))


@njit(cache=True, nogil=True)
def line_pass(px: NDArray[np.uint8], index: NDArray[np.intp], count: NDArray[np.int64],
              free: NDArray[np.bool_], ring_line: NDArray[np.uint8], rings: int,
              red_start: int, red_width: int, red_s_min: int, red_v_min: int,
              dark_level: int, bright_level: int, bright_s_max: int, body: NDArray[np.intp]
              ) -> tuple[NDArray[np.int64], NDArray[np.int64], int, int, int, NDArray[np.int64]]:
    """One walk along every scan line's pixels (``index`` (N, S) flat ROI indices, ``count`` (N,)
    real pixels each, ``free`` (N, S) the pixels a hit may be found on), then along the body's
    samples ``body`` (M,) flat ROI indices (:func:`omnilab.vision.stage.body_samples`; empty when
    the frame's black level needs none).

    Returns (red_first (N,) index along each line of its first free red pixel, -1 none; hist
    (rings, 256) V histogram of the free pixels per ring ``ring_line`` (N, S); n_free; n_dark
    (V <= dark_level); n_bright (V >= bright_level and S <= bright_s_max); body_hist (256,) V
    histogram of the body's samples). Red: hue code c with (c - red_start) mod 256 <= red_width
    (none when red_width < 0), S >= red_s_min, V >= red_v_min."""
    n = index.shape[0]
    red_first = np.full(n, -1, dtype=np.int64)
    hist = np.zeros((rings, 256), dtype=np.int64)
    n_free = n_dark = n_bright = 0
    for i in range(n):
        for s in range(count[i]):
            if not free[i, s]:
                continue
            p = index[i, s]
            b, g, r = np.int64(px[p, 0]), np.int64(px[p, 1]), np.int64(px[p, 2])
            v, vmin = max(b, g, r), min(b, g, r)  # HSV's parts only as far as they are needed
            n_free += 1
            hist[ring_line[i, s], v] += 1
            if v <= dark_level:
                n_dark += 1
            if v >= bright_level and saturation_of(v, vmin) <= bright_s_max:
                n_bright += 1
            if (red_first[i] < 0 and red_width >= 0 and v >= red_v_min and saturation_of(v, vmin) >= red_s_min
                    and ((hue_of(b, g, r, v, vmin) - red_start) & 255) <= red_width):
                red_first[i] = s
    body_hist = np.zeros(256, dtype=np.int64)
    for j in range(body.shape[0]):
        p = body[j]
        body_hist[max(px[p, 0], px[p, 1], px[p, 2])] += 1
    return red_first, hist, n_free, n_dark, n_bright, body_hist


@njit(cache=True, nogil=True)
def floor_level(hist: NDArray[np.int64], percentile: float) -> float:
    """Grey level at ``percentile`` % of a 256-bin V histogram (the floor's brightness): the first
    level whose cumulative count reaches ``percentile`` % of the total; 0 for an empty histogram."""
    total = 0
    for v in range(hist.shape[0]):
        total += hist[v]
    if total <= 0:
        return 0.0
    target = total * percentile / 100.0
    c = 0
    for v in range(hist.shape[0]):
        c += hist[v]
        if c >= target:
            return float(v)
    return float(hist.shape[0])


@njit(cache=True, nogil=True)
def body_black(body_hist: NDArray[np.int64], percentile: float) -> float:
    """The body's black level: the ``percentile`` of V on its samples, from their V histogram
    ``body_hist`` (256,): the value of rank ``int(percentile / 100 (n - 1))`` of the n samples
    (what ``np.partition`` of the samples' V puts there); nan without samples."""
    n = 0
    for v in range(body_hist.shape[0]):
        n += body_hist[v]
    if n == 0:
        return np.nan
    rank = int(percentile / 100.0 * (n - 1))
    c = 0
    for v in range(body_hist.shape[0]):
        c += body_hist[v]
        if c > rank:
            return float(v)
    return float(body_hist.shape[0])


@njit(cache=True, nogil=True)
def levels_pass(hist: NDArray[np.int64], body_hist: NDArray[np.int64], has_body: bool, floor_percentile: float,
                black_percentile: float, v_max: int, floor_reference: float, black_reference: float,
                setup_black: float, setup_floor: float
                ) -> tuple[NDArray[np.uint8], float, float, NDArray[np.float64]]:
    """The "levels" exposure's black level (:func:`omnilab.vision.stage.black_level` gives the rule)
    from ``hist`` (K, 256), the V histogram of the free scan-line pixels per sector, and ``body_hist``
    (256,), the body's samples' (``has_body``: the self-mask has inner pixels; else the fixed
    ``v_max``); ``setup_black`` and ``setup_floor`` the levels the setup measured (0: none).

    Returns (levels (256,) uint8 the black level of each sector index (the last sector's beyond
    K), threshold (the sectors' middle level), black (the body's, nan without it), floors (K,))."""
    k = hist.shape[0]
    whole_hist = np.zeros(hist.shape[1], dtype=np.int64)
    for j in range(k):
        whole_hist += hist[j]
    whole = floor_level(whole_hist, floor_percentile)
    floors = np.full(k, whole)  # one sector: the whole frame's
    if k > 1:
        for j in range(k):
            if hist[j].sum() >= 64:  # sectors with fewer free pixels take the whole frame's
                floors[j] = floor_level(hist[j], floor_percentile)
    thr = np.full(k, v_max, dtype=np.uint8)  # a self-mask with no inner pixels: the fixed level
    black = np.nan
    if has_body:
        black = body_black(body_hist, black_percentile)
        mid = np.sort(floors)[k // 2]
        if setup_floor > setup_black > 0 and mid > black > 0:  # the setup's own levels: its light -> this frame's
            gamma = min(max(np.log(mid / black) / np.log(setup_floor / setup_black), 0.3), 3.0)
            t0 = v_max * setup_floor / floor_reference  # the floor rule's level at the setup's light
            t = floors * (t0 / setup_floor) ** gamma
        else:
            frac = (v_max - black_reference) / (floor_reference - black_reference)
            expected = black_reference * mid / floor_reference
            ref = expected if black > 2.0 * expected else black  # a light body is no black reference: the floor alone
            t = ref + frac * (floors - ref)
        for j in range(k):
            thr[j] = np.uint8(min(max(np.rint(min(t[j], floors[j] - 1.0)), 1.0), 254.0))
    levels = np.full(256, thr[k - 1], dtype=np.uint8)
    levels[:k] = thr
    return levels, float(np.sort(thr)[k // 2]), black, floors


@njit(cache=True, nogil=True)
def obstacle_pass(px: NDArray[np.uint8], height: int, width: int, index: NDArray[np.intp],
                  line_map: NDArray[np.int16], count: NDArray[np.int64], free: NDArray[np.bool_], use_free: bool,
                  distance: NDArray[np.float64], reach: NDArray[np.float64],
                  zone: NDArray[np.uint8], levels: NDArray[np.uint8], rule: int, s_max: int, mask: NDArray[np.uint8],
                  bridge_of: NDArray[np.int32], line_bridge: NDArray[np.int32], side_a: NDArray[np.intp],
                  side_b: NDArray[np.intp],
                  seeds: NDArray[np.uint8], use_seeds: bool, min_blob_px: int, min_run: int,
                  fringe: NDArray[np.int64], use_fringe: bool) -> NDArray[np.int64]:
    """Index along each scan line of its first hit, -1 none: the first of ``min_run`` line pixels
    (``index`` (N, S) flat ROI indices, ``line_map`` (N, S, 2) their (column, row))
    in a row that may carry a hit (``free``, when ``use_free``, and ``distance`` <= the line's
    ``reach``), are pixels of the noise filter's mask and lie in a kept blob: 8-connected within the
    (height, width) ROI, more than ``min_blob_px`` pixels and, when ``use_seeds``, a pixel with
    ``seeds`` set. See the module's docstring for the search.

    ``zone`` (height * width,) is each ROI pixel's zone code: 0 outside the searched region, else 1 +
    the index of the ring (or sector) its black level is set in, ``levels`` (256,) the black level of
    each ring index (one table read for both). A pixel q of the noise filter's mask is black
    (:func:`is_black` on ``px[q]`` (B, G, R), ``zone[q]``, ``levels[zone[q] - 1]``, ``mask[q]``), or a
    mount bridge pixel (``bridge_of[q]`` = k >= 0, outside the region as
    :func:`omnilab.vision.stage.mount_bridges` gives them: it is looked up only there; ``bridge_of`` is
    a placeholder when ``side_a`` is empty) whose two sides ``side_a[k]`` and ``side_b[k]`` are both
    black. ``line_bridge`` (N, S) is ``bridge_of`` at the line pixels
    (``bridge_of[index]``, read along the line by the first look at each line pixel; a
    placeholder too without bridges).

    With ``use_fringe``, a hit at line pixel s counts only if the pixels ``fringe[0, i, s]`` and
    ``fringe[1, i, s]`` of the same line (-1: none) are hits too
    (:func:`omnilab.vision.stage.fringe_partners`, the mount-fringe check): they are judged right after
    s, by the same code."""
    n = index.shape[0]
    first = np.full(n, -1, dtype=np.int64)
    state = np.zeros(height * width, dtype=np.uint8)  # 0 unseen, 1 queued now, 2 kept, 3 too small
    queue = np.empty((height * width, 2), dtype=np.int32)  # (row, column) of the queued pixels
    has_mask = rule == RULE_MASK
    has_bridges = side_a.shape[0] > 0
    zone_level = np.zeros(256, dtype=np.uint8)  # the black level of each zone code (0: outside the region)
    zone_level[1:] = levels[:255]
    judge = np.empty(3, dtype=np.int64)  # the line pixels a hit at s needs: s, then its fringe partners
    for i in range(n):
        run = 0
        for s in range(count[i]):
            hit = False
            if (not use_free or free[i, s]) and distance[i, s] <= reach[i]:
                judge[0], n_judge = s, 1
                c = 0
                while c < n_judge:  # s, then (once s is a hit) its fringe partners
                    t = judge[c]
                    hit = False
                    if c > 0 and not (t < count[i] and (not use_free or free[i, t]) and distance[i, t] <= reach[i]):
                        break  # a partner that may carry no hit: no hit at s
                    p = index[i, t]
                    if state[p] == 2:
                        hit = True
                    elif state[p] == 0 and (is_black(np.int64(px[p, 0]), np.int64(px[p, 1]), np.int64(px[p, 2]), zone[p],
                                                     zone_level[zone[p]], mask[p] if has_mask else 0, rule, s_max)
                                            or (has_bridges and line_bridge[i, t] >= 0)):  # a quick look first: most are floor
                        # Breadth-first search of p's blob, stopped once it is known to be kept. The
                        # first round examines p itself, then its neighbours; every later one the 8
                        # neighbours of the next queued pixel: one place where a pixel is judged.
                        head = tail = 0
                        r0, c0 = np.int64(line_map[i, t, 1]), np.int64(line_map[i, t, 0])
                        seeded = not use_seeds
                        kept = False
                        start = True
                        while True:
                            for k in range(0 if start else 1, 9):
                                rr, cc = r0 + NEIGHBOUR_ROW[k], c0 + NEIGHBOUR_COL[k]
                                if rr < 0 or rr >= height or cc < 0 or cc >= width:
                                    continue
                                q = rr * width + cc
                                sq = state[q]
                                if sq == 2:  # a pixel of a kept blob: this is that blob
                                    kept = True
                                    break
                                if sq == 0:
                                    zq = zone[q]
                                    black = is_black(np.int64(px[q, 0]), np.int64(px[q, 1]), np.int64(px[q, 2]),
                                                     zq, zone_level[zq], mask[q] if has_mask else 0, rule, s_max)
                                    if not black and has_bridges and zq == 0 and bridge_of[q] >= 0:  # a bridge: outside the region
                                        a, b = side_a[bridge_of[q]], side_b[bridge_of[q]]
                                        black = (is_black(np.int64(px[a, 0]), np.int64(px[a, 1]), np.int64(px[a, 2]),
                                                          zone[a], zone_level[zone[a]], mask[a] if has_mask else 0, rule,
                                                          s_max)
                                                 and is_black(np.int64(px[b, 0]), np.int64(px[b, 1]), np.int64(px[b, 2]),
                                                              zone[b], zone_level[zone[b]], mask[b] if has_mask else 0,
                                                              rule, s_max))
                                    if black:
                                        state[q] = 1
                                        queue[tail, 0], queue[tail, 1] = rr, cc
                                        tail += 1
                                        if use_seeds and seeds[q] != 0:
                                            seeded = True
                                if tail == 0:  # p itself is not black: no blob
                                    break
                            if tail > min_blob_px and seeded:
                                kept = True
                            if start:  # p's neighbours were examined in the first round
                                start = False
                                head = 1
                            if kept or head >= tail:
                                break
                            r0, c0 = np.int64(queue[head, 0]), np.int64(queue[head, 1])
                            head += 1
                        mark = np.uint8(2) if kept else np.uint8(3)
                        for j in range(tail):
                            state[queue[j, 0] * width + queue[j, 1]] = mark
                        hit = kept
                    if not hit:  # s, or a partner it needs, is no hit
                        break
                    if c == 0 and use_fringe:  # s is a hit: the partners it needs are judged next
                        for f in range(2):
                            t = fringe[f, i, s]
                            if t >= 0:
                                judge[n_judge] = t
                                n_judge += 1
                    c += 1
            if hit:
                run += 1
                if run >= min_run:
                    first[i] = s - min_run + 1
                    break
            else:
                run = 0
    return first



@njit(cache=True, nogil=True)
def edge_pass(px: NDArray[np.uint8], index: NDArray[np.intp], distance: NDArray[np.float64], free: NDArray[np.bool_],
              hit_index: NDArray[np.int64], ranges: NDArray[np.float64], level: float, window: int, max_range: float,
              floor_lo: int, floor_hi: int, black_px: int, min_contrast: float
              ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`omnilab.vision.stage.refine_edges` (its docstring gives the rule), line by line: V =
    max(B, G, R) of the ``floor_hi`` pixels before each first obstacle pixel, the pixel itself and
    the next ``black_px - 1``; the local floor level the median of the pixels ``floor_hi`` to
    ``floor_lo`` before it (four of them), the local black level the minimum from the pixel on.
    Returns (ranges (N,) m, refined (N,) bool)."""
    n, s = index.shape
    out = ranges.copy()
    refined = np.zeros(n, dtype=np.bool_)
    at = max(floor_hi, window + 1)  # the first obstacle pixel's place in the neighbourhood
    v = np.empty(at + black_px, dtype=np.float64)
    fl = np.empty(floor_hi - floor_lo + 1, dtype=np.float64)
    for i in range(n):
        h = hit_index[i]
        if h - at < 0 or h + black_px >= s or not np.isfinite(ranges[i]):
            continue
        ok = True
        for c in range(at + black_px):  # the neighbourhood: all free (no body's edge, no mount)
            t = h - at + c
            if not free[i, t]:
                ok = False
                break
            p = index[i, t]
            v[c] = max(px[p, 0], px[p, 1], px[p, 2])
        if not ok:
            continue
        for c in range(fl.shape[0]):
            fl[c] = v[at - floor_hi + c]
        fl.sort()
        floor = 0.5 * (fl[1] + fl[2])
        black = v[at]
        for c in range(1, black_px):
            black = min(black, v[at + c])
        if not floor - black >= min_contrast:
            continue
        cut = black + level * (floor - black)
        j = at  # the first pixel at or below the level, walking back from the hit
        going = True
        for b in range(1, window + 1):
            going = going and v[at - b] <= cut
            if going:
                j = at - b
        if going:  # at or below the level over the whole window: a dark stretch, not an edge
            continue
        v0, v1 = v[j - 1], v[j]
        f = min(max((v0 - cut) / max(v0 - v1, 1e-6), 0.0), 1.0)
        base = h + (j - at)
        c_prev = 0.5 * (distance[i, base - 1] + distance[i, base])  # centre of the last pixel above the level
        c_this = 0.5 * (distance[i, base] + distance[i, base + 1])  # centre of the first at or below it
        pos = c_prev + f * (c_this - c_prev)
        if np.isfinite(pos) and pos <= max_range:
            out[i] = pos
            refined[i] = True
    return out, refined


@njit(cache=True, nogil=True)
def mount_pass(ranges: NDArray[np.float64], hit_index: NDArray[np.int64], distance: NDArray[np.float64],
               hidden_distance: NDArray[np.float64], line_start: NDArray[np.int64], max_range: float, k: int,
               tolerance: float) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
    """:func:`omnilab.vision.stage.mount_estimates` (its docstring gives the rule), line by line: for each
    hit just past a hidden stretch, the nearest directly seen hit within ``k`` lines on each side
    (the lines wrap round) whose range lies in [lo (1 - tolerance), hi (1 + tolerance)], then the
    interpolation by line index, clipped to [lo, hi]. Returns (ranges, behind, estimated)."""
    n = ranges.shape[0]
    behind = np.zeros(n, dtype=np.bool_)
    direct = np.zeros(n, dtype=np.bool_)
    lo = np.empty(n, dtype=np.float64)
    seen = np.empty(n, dtype=np.float64)
    for i in range(n):
        h = hit_index[i]
        f = max(h, 0)
        seen[i] = distance[i, f]
        lo[i] = hidden_distance[i, f]
        found = h >= 0 and np.isfinite(ranges[i])
        behind[i] = found and h != line_start[i] and lo[i] < seen[i]
        direct[i] = found and not behind[i] and h != line_start[i]
    estimated = np.zeros(n, dtype=np.bool_)
    out = ranges.copy()
    for i in range(n):
        if not behind[i]:
            continue
        lo_t, hi_t = lo[i] * (1.0 - tolerance), seen[i] * (1.0 + tolerance)
        va = vb = np.nan
        da = db = np.inf
        for j in range(1, k + 1):  # counter-clockwise: the nearest acceptable direct line
            q = (i + j) % n
            r = ranges[q]
            if direct[q] and np.isfinite(r) and r >= lo_t and r <= hi_t:
                va, da = r, float(j)
                break
        for j in range(1, k + 1):  # clockwise
            q = (i - j) % n
            r = ranges[q]
            if direct[q] and np.isfinite(r) and r >= lo_t and r <= hi_t:
                vb, db = r, float(j)
                break
        if np.isfinite(va) and np.isfinite(vb):
            est = (va * db + vb * da) / (da + db)
        elif np.isfinite(va):
            est = va
        else:
            est = vb
        if not np.isfinite(est):
            continue
        estimated[i] = True
        est = min(max(est, lo[i]), seen[i])
        if est <= max_range:
            out[i] = est
    return out, behind, estimated


@njit(cache=True, nogil=True)
def first_ranges(first: NDArray[np.int64], distance: NDArray[np.float64], entry_px: NDArray[np.float64],
                 max_range: float) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """:func:`omnilab.vision.stage.scan_from_first`: from each line's first hit ``first`` (N,) (-1
    none), its range ``distance[i, first]`` (inf beyond ``max_range``), the (u, v) px where the line
    enters that pixel ``entry_px[i, first]`` (NaN where the range is inf) and the index (-1 none).
    Returns (ranges (N,) m, hit_px (N, 2) px, index (N,))."""
    n = first.shape[0]
    ranges = np.full(n, np.inf)
    hit_px = np.full((n, 2), np.nan)
    index = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        f = first[i]
        if f < 0:
            continue
        index[i] = f
        if distance[i, f] <= max_range:
            ranges[i] = distance[i, f]
            hit_px[i, 0], hit_px[i, 1] = entry_px[i, f, 0], entry_px[i, f, 1]
    return ranges, hit_px, index


@njit(cache=True, nogil=True)
def scan_pass(first: NDArray[np.int64], report: NDArray[np.float64], entry_px: NDArray[np.float64], max_range: float,
              px: NDArray[np.uint8], index: NDArray[np.intp], distance: NDArray[np.float64], free: NDArray[np.bool_],
              edge_level: float, window: int, floor_lo: int, floor_hi: int, black_px: int, min_contrast: float,
              neighbours: bool, hidden_distance: NDArray[np.float64], line_start: NDArray[np.int64], k: int,
              tolerance: float, usable: NDArray[np.bool_], b_ranges: NDArray[np.float64], b_px: NDArray[np.float64],
              b_index: NDArray[np.int64]):
    """The obstacle scan from each line's first hit ``first`` (N,), as
    :func:`omnilab.vision.stage.process_frame` describes it, in one call: the range a hit is reported
    at (``report`` (N, S) m, :func:`first_ranges`), then with ``edge_level`` > 0 the sub-pixel edges
    (:func:`edge_pass` on ``px``, ``index``, ``distance`` (N, S) the lines' entry distances, ``free``,
    with ``window``, ``floor_lo``, ``floor_hi``, ``black_px``, ``min_contrast``), then with
    ``neighbours`` the ranges behind the mount (:func:`mount_pass`, ``hidden_distance``,
    ``line_start``, ``k``, ``tolerance``), then on the lines not ``usable`` nothing known, for the
    obstacles and for the boundary scan (``b_ranges``, ``b_px``, ``b_index``): ranges inf, image
    points NaN, indices -1.

    Returns (ranges (N,), hit_px (N, 2), hit_index (N,), behind (N,), estimated (N,), b_ranges,
    b_px, b_index); behind and estimated are all False without ``neighbours``."""
    ranges, hit_px, hit_index = first_ranges(first, report, entry_px, max_range)
    if edge_level > 0:
        ranges = edge_pass(px, index, distance, free, hit_index, ranges, edge_level, window, max_range,
                           floor_lo, floor_hi, black_px, min_contrast)[0]
    n = first.shape[0]
    behind = np.zeros(n, dtype=np.bool_)
    estimated = np.zeros(n, dtype=np.bool_)
    if neighbours:
        ranges, behind, estimated = mount_pass(ranges, hit_index, distance, hidden_distance, line_start, max_range,
                                               k, tolerance)
    b_ranges, b_px, b_index = b_ranges.copy(), b_px.copy(), b_index.copy()
    for i in range(n):
        if not usable[i]:  # no usable floor: nothing is known along the line, never "blocked"
            ranges[i] = b_ranges[i] = np.inf
            hit_px[i, 0] = hit_px[i, 1] = b_px[i, 0] = b_px[i, 1] = np.nan
            hit_index[i] = b_index[i] = -1
    return ranges, hit_px, hit_index, behind, estimated, b_ranges, b_px, b_index


@njit(cache=True, nogil=True)
def boundary_pass(px: NDArray[np.uint8], index: NDArray[np.intp], count: NDArray[np.int64], free: NDArray[np.bool_],
                  distance: NDArray[np.float64], red_start: int, red_width: int, red_s_min: int, red_v_min: int,
                  max_width: float, black_level: int) -> NDArray[np.int64]:
    """Index along each scan line of the first free pixel of its first red run that looks like a line
    on the floor, -1 none (``VisionParams.boundary_max_width``): a run of red free pixels (red as in
    :func:`line_pass`; pixels not free neither end nor join a run) counts when its floor distance
    from its first to its last pixel's entry is at most ``max_width`` m and the free pixel after it
    is not black (V above ``black_level``): a field line is thin and lies on the floor, a robot's
    bumper rises from the floor (its image runs on along the line, in floor distance) and has the
    robot's body behind it. A run reaching the line's end is judged on its width alone."""
    n = index.shape[0]
    first = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        start = last = -1
        for s in range(count[i]):
            if not free[i, s]:
                continue
            p = index[i, s]
            b, g, r = np.int64(px[p, 0]), np.int64(px[p, 1]), np.int64(px[p, 2])
            v, vmin = max(b, g, r), min(b, g, r)
            red = (red_width >= 0 and v >= red_v_min and saturation_of(v, vmin) >= red_s_min
                   and ((hue_of(b, g, r, v, vmin) - red_start) & 255) <= red_width)
            if red:
                if start < 0:
                    start = s
                last = s
                continue
            if start >= 0:
                if distance[i, last] - distance[i, start] <= max_width and v > black_level:
                    first[i] = start
                    break
                start = last = -1
        if first[i] < 0 and start >= 0 and distance[i, last] - distance[i, start] <= max_width:
            first[i] = start
    return first
