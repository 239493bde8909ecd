"""The vision stage's compiled pass (omnilab.vision.kernels) against independent answers: OpenCV's
HSV conversion on every colour; the line pass against the scan-line pixels
converted by OpenCV; the bounded line search against the literal BFS on Hypothesis masks (with
bridges, seeds, rings of black levels, every rule); whole frames against the whole-ROI labelling and
the literal BFS (``filter="label"``, ``"literal"``): the same scans, pixel for pixel."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from omnilab.camera.model import load_calibration
from omnilab.geometry import Pose2
from omnilab.sim.camera_presets import (
    realistic_calibration,
    realistic_options,
    realistic_vision_calibration,
    realistic_vision_params,
)
from omnilab.sim.field import generate_layout
from omnilab.sim.render import OmniCamera, RenderOptions
from omnilab.vision import kernels as vk
from omnilab.vision.bfs import filter_blobs_literal
from omnilab.vision.health import check_pixels
from omnilab.vision.stage import (
    EDGE_BLACK_PX,
    EDGE_FLOOR_PX,
    EDGE_MIN_CONTRAST,
    VisionParams,
    _ring_tables,
    body_black,
    body_samples,
    colour_mask,
    geometry_for,
    hue_codes,
    mount_estimates,
    process_frame,
    refine_edges,
    to_hsv,
    with_bridges,
)

CAL = load_calibration()


@njit(cache=True)
def _hsv_all(px, out):
    for k in range(px.shape[0]):
        h, s, v = vk.hsv_of(np.int64(px[k, 0]), np.int64(px[k, 1]), np.int64(px[k, 2]))
        out[k, 0], out[k, 1], out[k, 2] = h, s, v


def test_hsv_of_equals_opencv_on_every_colour() -> None:
    c = np.arange(1 << 24, dtype=np.uint32)
    px = np.stack([c & 255, (c >> 8) & 255, c >> 16], axis=-1).astype(np.uint8)
    out = np.empty_like(px)
    _hsv_all(px, out)
    ref = cv2.cvtColor(px.reshape(4096, 4096, 3), cv2.COLOR_BGR2HSV_FULL).reshape(-1, 3)
    assert np.array_equal(out, ref)


def _ro(a, dtype=None):
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), masked=st.booleans(), radial=st.booleans(),
       band=st.sampled_from([(340.0, 20.0), (0.0, 360.0), (100.0, 160.0), (200.0, 190.0)]),
       red_s=st.integers(0, 200), red_v=st.integers(0, 200))
def test_line_pass_equals_the_scan_line_pixels_converted_by_opencv(seed, masked, radial, band, red_s, red_v) -> None:
    cal = realistic_vision_calibration(CAL) if masked else CAL
    p = VisionParams()
    geom = geometry_for(cal, p)
    rings = 10 if radial else 1
    tables = _ring_tables(geom, rings)
    rng = np.random.default_rng(seed)
    r0, r1, c0, c1 = geom.roi
    roi = rng.integers(0, 256, (r1 - r0, c1 - c0, 3), dtype=np.uint8)
    roi[rng.random(roi.shape[:2]) < 0.3] //= 4  # dark pixels too
    start, width = hue_codes(*band)
    hp = p.health
    body = body_samples(geom)
    red_first, hist, n_free, n_dark, n_bright, body_hist = vk.line_pass(
        roi.reshape(-1, 3), geom.lines.index, geom.lines.count, geom.line_free, tables.ring_line, rings,
        start, width, red_s, red_v, hp.dark_level, hp.bright_level, hp.bright_s_max, body)
    # independently: OpenCV's HSV of the line pixels and numpy
    h, s, v = to_hsv(geom.on_lines(roi))
    free = geom.line_free
    red = colour_mask(h, s, v, band[0], band[1], red_s, red_v).astype(bool) & free
    want_first = np.where(red.any(axis=1), red.argmax(axis=1), -1)
    np.testing.assert_array_equal(red_first, want_first)
    want_hist = np.bincount(tables.ring_free * 256 + v[free], minlength=rings * 256).reshape(rings, 256)
    np.testing.assert_array_equal(hist, want_hist)
    ref = check_pixels(v[free], s[free], 10.0, hp)
    assert n_free == free.sum()
    assert n_dark / n_free == ref.dark_fraction and n_bright / n_free == ref.bright_fraction
    # the body's samples: their V histogram (OpenCV's V), and its percentile as np.partition gives it
    body_v = to_hsv(roi)[2].reshape(-1)[body]
    assert body.size > 0 if masked else body.size == 0
    np.testing.assert_array_equal(body_hist, np.bincount(body_v, minlength=256))
    if masked:
        for q in (0.0, 10.0, 37.5, 100.0):
            i = int(q / 100.0 * (body_v.size - 1))
            assert body_black(body_hist, q) == float(np.partition(body_v, i)[i])


def _first_of_runs(hits: np.ndarray, m: int) -> np.ndarray:
    out = np.full(hits.shape[0], -1)
    for i, row in enumerate(hits):
        for s in range(row.size - m + 1):
            if row[s:s + m].all():
                out[i] = s
                break
    return out


@settings(max_examples=300, deadline=None)
@given(h=st.integers(1, 18), w=st.integers(1, 18), seed=st.integers(0, 2**31 - 1),
       dark=st.floats(0.1, 0.9), rule=st.sampled_from([vk.RULE_VALUE, vk.RULE_VALUE_SAT, vk.RULE_MASK]),
       rings=st.integers(1, 4), min_blob=st.integers(0, 20), min_run=st.integers(1, 3),
       n_bridges=st.integers(0, 12), use_seeds=st.booleans(), use_free=st.booleans(), use_fringe=st.booleans())
def test_line_search_equals_the_literal_bfs_on_random_masks(h, w, seed, dark, rule, rings, min_blob, min_run,
                                                             n_bridges, use_seeds, use_free, use_fringe) -> None:
    rng = np.random.default_rng(seed)
    n_px = h * w
    px = rng.integers(0, 256, (n_px, 3), dtype=np.uint8)
    px[rng.random(n_px) < dark] //= 3
    region = _ro(rng.random(n_px) < 0.9, np.uint8)
    ring = _ro(rng.integers(0, rings, n_px), np.uint8)
    levels = np.zeros(256, np.uint8)
    levels[:rings] = rng.integers(40, 120, rings)
    s_max = int(rng.integers(0, 256))
    mask = (rng.random(n_px) < dark).astype(np.uint8)
    # bridges: distinct pixels outside the region (the mount's, as mount_bridges gives them), each with two side pixels
    at = rng.permutation(np.flatnonzero(region == 0))[:n_bridges]
    side_a, side_b = _ro(rng.integers(0, n_px, at.size), np.intp), _ro(rng.integers(0, n_px, at.size), np.intp)
    bridge_of = np.full(n_px if at.size else 1, -1, np.int32)
    bridge_of[at] = np.arange(at.size)
    seeds = _ro(rng.random(n_px) < 0.2, np.uint8) if use_seeds else _ro(np.zeros(1), np.uint8)
    # scan lines: random pixel sequences
    n, s_len = int(rng.integers(1, 7)), int(rng.integers(1, 26))
    index = rng.integers(0, n_px, (n, s_len))
    count = rng.integers(0, s_len + 1, n)
    free = rng.random((n, s_len)) < 0.8
    distance = rng.uniform(0, 4, (n, s_len))
    reach = np.where(rng.random(n) < 0.5, np.inf, rng.uniform(0, 4, n))
    line_map = np.stack([index % w, index // w], axis=-1)
    # the fringe check: some line pixels need another pixel of their line to be a hit too
    fringe = np.where(rng.random((2, n, s_len)) < 0.3, rng.integers(0, s_len, (2, n, s_len)), -1)
    line_bridge = bridge_of[index] if at.size else np.full((1, 1), -1, np.int32)  # as the stage's tables
    first = vk.obstacle_pass(px, h, w, _ro(index, np.intp), _ro(line_map, np.int16), _ro(count, np.int64),
                             _ro(free), use_free, _ro(distance, np.float64), reach,
                             _ro(np.where(region != 0, ring + 1, 0), np.uint8), levels, rule,
                             s_max, mask, _ro(bridge_of), _ro(line_bridge), side_a, side_b, seeds, use_seeds,
                             min_blob, min_run,
                             _ro(fringe, np.int64), use_fringe)
    # independently: the obstacle rule in numpy / OpenCV, the bridges, the paper's queue search
    value = px.max(axis=1)
    sat = cv2.cvtColor(px[None], cv2.COLOR_BGR2HSV_FULL)[0, :, 1]
    if rule == vk.RULE_MASK:
        black = mask.astype(bool)
    else:
        black = region.astype(bool) & (value <= levels[ring])
        if rule == vk.RULE_VALUE_SAT:
            black &= sat <= s_max
    blob = black.copy()
    blob[at[black[side_a] & black[side_b]]] = True
    kept = filter_blobs_literal(blob.reshape(h, w), min_blob,
                                seeds.astype(bool).reshape(h, w) if use_seeds else None).kept_mask.ravel()
    hits = kept[index] & (distance <= reach[:, None]) & (np.arange(s_len)[None, :] < count[:, None])
    if use_free:
        hits &= free
    if use_fringe:  # judged on the hits as they are, then dropped
        rows = np.arange(n)[:, None]
        bad = np.zeros_like(hits)
        for partner in fringe:
            bad |= hits & (partner >= 0) & ~hits[rows, np.maximum(partner, 0)]
        hits = hits & ~bad
    np.testing.assert_array_equal(first, _first_of_runs(hits, min_run))


# -- whole frames --------------------------------------------------------------------------------

def _blotches(img: np.ndarray, rng: np.random.Generator, k: int) -> np.ndarray:
    """Dark ellipses and strokes of random size across the frame (across the mount's struts and rod
    too), and a little noise."""
    out = img.copy()
    hgt, wid = out.shape[:2]
    for _ in range(k):
        centre = (int(rng.integers(0, wid)), int(rng.integers(0, hgt)))
        axes = (int(rng.integers(1, 30)), int(rng.integers(1, 12)))
        grey = int(rng.integers(0, 110))
        cv2.ellipse(out, centre, axes, float(rng.uniform(0, 180)), 0, 360, (grey, grey, grey + 10), -1)
    noise = rng.normal(0, 6, out.shape)
    return np.clip(out + noise, 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def frames():
    """(calibration seen by vision, params, frames): the clean camera and the realistic preset with its
    self-mask, rendered frames with dark blotches added."""
    rng = np.random.default_rng(11)
    out = []
    for masked in (False, True):
        true_cal = realistic_calibration(CAL) if masked else CAL
        cal = realistic_vision_calibration(CAL) if masked else CAL
        params = realistic_vision_params() if masked else VisionParams()
        imgs = []
        for k in range(3):
            layout = generate_layout(300 + k)
            opts = realistic_options(seed=k) if masked else RenderOptions(noise_std=6.0, lighting=0.4, seed=k)
            img = OmniCamera(true_cal, layout, opts).render(Pose2(-1.5 + k, 0.2 * k, 0.7 * k)).image
            imgs.append(img)
            imgs.append(_blotches(img, rng, 60))
        out.append((cal, params, imgs))
    return out


VARIANTS = [
    {},
    {"exposure": "radial"},
    {"exposure": "floor", "s_max": 110},
    {"obstacle_method": "adaptive_grey"},
    {"min_hit_run": 2, "min_blob_px": 60},
    {"seed_radius_px": 140.0},
    {"stop_at_boundary": False, "behind_mount": "seen", "min_blob_px": 1500},
    {"fringe_check": False, "edge_level": 0.0, "mask_margin_px": 2},  # the realistic preset's earlier rules
]


def _same(a, b) -> None:
    for f in ("ranges", "boundary", "hit_px", "boundary_px", "usable"):
        np.testing.assert_array_equal(getattr(a.scan, f), getattr(b.scan, f), err_msg=f)
    np.testing.assert_array_equal(a.hit_index, b.hit_index)
    np.testing.assert_array_equal(a.boundary_index, b.boundary_index)
    for f in ("behind_mount", "mount_estimated"):
        x, y = getattr(a, f), getattr(b, f)
        assert (x is None) == (y is None)
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=f)
    assert a.threshold == b.threshold and a.ok == b.ok and a.health == b.health


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: ",".join(f"{k}={x}" for k, x in v.items()) or "default")
def test_the_line_search_gives_the_whole_roi_labellings_scans(frames, variant) -> None:
    joined = 0
    for cal, params, imgs in frames:
        p = params.replace(**variant)
        for img in imgs:
            fast = process_frame(img, cal, p)
            label = process_frame(img, cal, p.replace(filter="label"))
            _same(fast, label)
            # the lazily computed whole-ROI masks are the labelling's
            np.testing.assert_array_equal(fast.obstacle_roi, label.obstacle_roi)
            np.testing.assert_array_equal(fast.kept_mask, label.kept_mask)
            if fast.geometry.bridges is not None:
                joined += int((fast.blob_mask & ~fast.obstacle_roi.astype(bool)).sum())
    assert joined > 0  # the blotches did join pieces across the mount


def test_the_line_search_gives_the_literal_bfs_scans(frames) -> None:
    for cal, params, imgs in frames:
        for img in imgs[1::2]:
            fast = process_frame(img, cal, params)
            lit = process_frame(img, cal, params.replace(filter="literal"))
            _same(fast, lit)
            np.testing.assert_array_equal(fast.kept_mask, lit.kept_mask)
            np.testing.assert_array_equal(with_bridges(lit.obstacle_roi, lit.geometry), fast.blob_mask)


def mount_estimates_numpy(ranges, hit_index, distance, hidden_distance, line_start, max_range, k, tolerance):
    """``omnilab.vision.stage.mount_estimates``'s rule written with whole-array numpy steps (np.roll for
    the neighbouring lines), the reference for the compiled ``mount_pass``."""
    n = ranges.shape[0]
    rows = np.arange(n)
    first = np.maximum(hit_index, 0)
    found = (hit_index >= 0) & np.isfinite(ranges)
    seen_d = distance[rows, first]
    lo = hidden_distance[rows, first]
    behind = found & (hit_index != line_start) & (lo < seen_d)
    direct = found & ~behind & (hit_index != line_start)
    r_dir = np.where(direct, ranges, np.nan)
    lo_t, hi_t = lo * (1.0 - tolerance), seen_d * (1.0 + tolerance)
    sides = []
    for sign in (1, -1):
        val, dist = np.full(n, np.nan), np.full(n, np.inf)
        for j in range(k, 0, -1):  # nearer lines overwrite farther ones
            r = np.roll(r_dir, -sign * j)  # r[i] = r_dir[i + sign j]
            ok = np.isfinite(r) & (r >= lo_t) & (r <= hi_t)
            val, dist = np.where(ok, r, val), np.where(ok, j, dist)
        sides.append((val, dist))
    (va, da), (vb, db) = sides
    both = np.isfinite(va) & np.isfinite(vb)
    with np.errstate(invalid="ignore"):
        est = np.where(both, (va * db + vb * da) / np.where(both, da + db, 1.0), np.where(np.isfinite(va), va, vb))
    estimated = behind & np.isfinite(est)
    est = np.clip(est, lo, seen_d)
    return np.where(estimated & (est <= max_range), est, ranges), behind, estimated


@settings(max_examples=300, deadline=None)
@given(n=st.integers(3, 40), s=st.integers(2, 12), seed=st.integers(0, 2**31 - 1), k=st.integers(1, 4),
       tolerance=st.sampled_from([0.0, 0.1, 0.3]), max_range=st.sampled_from([0.5, 1.0, np.inf]))
def test_mount_pass_equals_the_numpy_rule(n, s, seed, k, tolerance, max_range) -> None:
    """Random lines: pixel entry distances increasing along each line, a hidden stretch before some
    pixels (``hidden_distance`` below the pixel's own distance), hits anywhere or none, some ranges
    infinite; the compiled pass and the numpy rule agree bit for bit."""
    rng = np.random.default_rng(seed)
    distance = np.cumsum(rng.uniform(0.01, 0.2, (n, s)), axis=1)
    hidden = np.where(rng.random((n, s)) < 0.4, distance - rng.uniform(0.0, 0.3, (n, s)), distance)
    hit = rng.integers(-1, s, n).astype(np.int64)
    start = rng.integers(0, 2, n).astype(np.int64)
    ranges = np.where(hit >= 0, hidden[np.arange(n), np.maximum(hit, 0)], np.inf)
    ranges = np.where(rng.random(n) < 0.1, np.inf, ranges)
    want = mount_estimates_numpy(ranges, hit, distance, hidden, start, max_range, k, tolerance)
    got = vk.mount_pass(ranges, hit, distance, hidden, start, max_range, k, tolerance)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


def first_ranges_numpy(first, distance, entry_px, max_range):
    """``omnilab.vision.stage.scan_from_first``'s rule in whole-array numpy steps (a flat gather),
    the reference for the compiled ``first_ranges``."""
    found = first >= 0
    s = distance.shape[1]
    flat = np.arange(0, first.shape[0] * s, s) + np.maximum(first, 0)
    dist = distance.reshape(-1).take(flat)
    ok = found & (dist <= max_range)
    return (np.where(ok, dist, np.inf), np.where(ok[:, None], entry_px.reshape(-1, 2).take(flat, axis=0), np.nan),
            np.where(found, first, -1))


def test_scan_pass_is_the_scan_steps_one_after_the_other(frames) -> None:
    """The compiled scan pass against its steps taken one by one in numpy and through the stage's own
    functions (first_ranges' numpy reading, refine_edges, mount_estimates, the unusable lines' np.where),
    on the real frames' pixels and geometry: their own first hits, and random ones (any pixel of a line,
    or none)."""
    rng = np.random.default_rng(3)
    unusable = 0
    for cal, params, imgs in frames:
        for variant in ({}, {"behind_mount": "seen", "edge_level": 0.3}, {"edge_level": 0.0, "max_range": 1.5}):
            p = params.replace(**variant)
            geom = geometry_for(cal, p)
            lines = geom.lines
            usable = geom.line_usable
            unusable += int((~usable).sum())
            neighbours = geom.has_mask and p.behind_mount == "neighbours"
            report = geom.hidden_distance if geom.has_mask and p.behind_mount != "seen" else lines.distance
            for img in imgs[:2]:
                res = process_frame(img, cal, p)
                px = res.image_roi.reshape(-1, 3)
                b = first_ranges_numpy(res.boundary_index, report, lines.entry_px, p.max_range)
                for first in (res.hit_index, rng.integers(-1, lines.count[:, None].clip(1), (lines.n, 1))[:, 0]):
                    first = first.astype(np.int64)
                    ranges, hit_px, hit_index = first_ranges_numpy(first, report, lines.entry_px, p.max_range)
                    if p.edge_level > 0:
                        ranges = refine_edges(px, lines.index, lines.distance, geom.line_free, hit_index, ranges,
                                              p.edge_level, p.edge_window_px, p.max_range)[0]
                    behind = estimated = np.zeros(lines.n, bool)
                    if neighbours:
                        ranges, behind, estimated = mount_estimates(ranges, hit_index, geom, p.max_range,
                                                                    p.neighbour_lines, p.neighbour_tolerance)
                    want = (np.where(usable, ranges, np.inf), np.where(usable[:, None], hit_px, np.nan),
                            np.where(usable, hit_index, -1), behind, estimated, np.where(usable, b[0], np.inf),
                            np.where(usable[:, None], b[1], np.nan), np.where(usable, b[2], -1))
                    got = vk.scan_pass(first, report, lines.entry_px, float(p.max_range), px, lines.index,
                                       lines.distance, geom.line_free, float(p.edge_level), p.edge_window_px,
                                       EDGE_FLOOR_PX[0], EDGE_FLOOR_PX[1], EDGE_BLACK_PX, EDGE_MIN_CONTRAST,
                                       neighbours, geom.hidden_distance, geom.line_start, p.neighbour_lines,
                                       p.neighbour_tolerance, usable, b[0], b[1], b[2])
                    for g, w in zip(got, want, strict=True):
                        np.testing.assert_array_equal(g, w)
                    np.testing.assert_array_equal(vk.first_ranges(first, report, lines.entry_px, p.max_range)[0],
                                                  first_ranges_numpy(first, report, lines.entry_px, p.max_range)[0])
    assert unusable > 0  # the self-mask leaves lines without usable floor
