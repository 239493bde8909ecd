"""Black levels that follow the light ("levels" exposure): hand-worked thresholds on drawn frames,
a brightness-invariance property, sectors for uneven light, the equality of the compiled and
the readable paths, and the compiled levels rule against its numpy reading."""

import math

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from omnilab.camera.model import load_calibration
from omnilab.vision import kernels as vk
from omnilab.vision.stage import Vision, VisionParams

CAL = load_calibration()
FLOOR_BGR = (50, 125, 46)  # V = 125 = floor_reference
BODY_BGR = (25, 25, 25)  # V = 25 = black_reference
BOX_BGR = (40, 40, 40)


def _frame(floor=FLOOR_BGR, dim_right: float = 1.0, box=BOX_BGR):
    """A carpet, the robot's body (a disc of 50 px, also the self-mask) and a box 0.8-1.2 m ahead at
    azimuth -20..20 deg; ``dim_right`` scales the floor's colour on the image's right half."""
    h, w = CAL.shape
    img = np.full((h, w, 3), floor, np.uint8)
    v, u = np.mgrid[0:h, 0:w]
    if dim_right != 1.0:
        img[u > CAL.cx] = np.rint(np.array(floor) * dim_right).astype(np.uint8)
    a = np.linspace(np.radians(-20), np.radians(20), 100)
    pts = np.concatenate([np.column_stack([0.8 * np.cos(a), 0.8 * np.sin(a)]),
                          np.column_stack([1.2 * np.cos(a[::-1]), 1.2 * np.sin(a[::-1])])])
    cv2.fillPoly(img, [np.rint(CAL.floor_to_pixel(pts) * 16).astype(np.int32)], box, cv2.LINE_8, shift=4)
    body = np.hypot(u - CAL.cx, v - CAL.cy) <= 50
    img[body] = BODY_BGR
    img[np.hypot(u - CAL.cx, v - CAL.cy) > CAL.outer_radius_px] = (8, 8, 8)
    return img, CAL.with_self_mask(body)


def _scaled(img, g):
    return np.clip(np.rint(img.astype(float) * g), 0, 255).astype(np.uint8)


def test_the_black_level_lies_between_the_bodys_black_and_the_floor_as_v_max_between_the_references() -> None:
    img, cal = _frame()
    p = VisionParams(exposure="levels")  # v_max 70, black_reference 25, floor_reference 125
    res = Vision(cal, p).process(img)
    # B = 25 (the body), F = 125 (the carpet, 75th percentile): T = 25 + (70 - 25) / (125 - 25) (125 - 25) = 70
    assert res.level.black == 25 and res.level.floor == (125.0,) and res.threshold == 70
    dim = Vision(cal, p).process(_scaled(img, 0.6))
    # B = 15, F = 75: T = 15 + 0.45 * 60 = 42
    assert dim.level.black == 15 and dim.level.floor == (75.0,) and dim.threshold == 42
    # the box (V 40 -> 24) is still seen where it was, the level midway between it and the carpet (75)
    np.testing.assert_allclose(dim.scan.ranges, res.scan.ranges)
    assert np.isfinite(res.scan.ranges).sum() == 13  # the box spans -20 ... 20 deg: lines -18 ... 18 deg, 3 deg apart


@settings(max_examples=15, deadline=None)
@given(st.floats(0.6, 1.6))  # below 0.57 the carpet (V 125 g) is too dark for the frame health (V <= 70)
def test_ranges_do_not_move_when_the_brightness_changes(g) -> None:
    img, cal = _frame()
    vision = Vision(cal, VisionParams(exposure="levels"))
    ref = vision.process(img)
    got = vision.process(_scaled(img, g))
    assert got.ok
    np.testing.assert_allclose(got.scan.ranges, ref.scan.ranges)
    # T = round(B + 0.45 (F - B)) with B, F the rounded scaled levels
    b, f = round(25 * g), round(125 * g)
    assert got.threshold == min(max(round(b + 0.45 * (f - b)), b + 1), f - 1)


def test_without_a_self_mask_levels_is_the_fixed_level() -> None:
    img, cal = _frame()
    cal = cal.with_self_mask(None)
    a = Vision(cal, VisionParams(exposure="levels")).process(_scaled(img, 0.8))
    b = Vision(cal, VisionParams()).process(_scaled(img, 0.8))
    np.testing.assert_array_equal(a.scan.ranges, b.scan.ranges)
    assert a.threshold == b.threshold == 70 and np.isnan(a.level.black)


def test_sectors_follow_a_lamp_on_one_side() -> None:
    """The image's right half lit at half the brightness: one level for the frame puts the dim
    carpet (V 62) below it; per sector, the dim sectors get their own level (25 + 0.45 (62 - 25) = 42)."""
    img, cal = _frame(dim_right=0.5, box=(15, 15, 15))
    one = Vision(cal, VisionParams(exposure="levels")).process(img)
    four = Vision(cal, VisionParams(exposure="levels", exposure_sectors=4)).process(img)
    angles = np.degrees(one.scan.angles)
    # the dim half (image right, u > cx) is the robot's front: lines within 80 deg of azimuth 0
    front = np.abs((angles + 180) % 360 - 180) < 80
    assert (one.scan.ranges[front] < 0.5).all()  # the dim carpet taken for an obstacle
    ahead = np.abs((angles + 180) % 360 - 180) < 15
    np.testing.assert_allclose(four.scan.ranges[ahead], np.full(ahead.sum(), four.scan.ranges[0]), atol=0.03)
    assert 0.78 < four.scan.ranges[0] < 0.82
    side = front & ~(np.abs((angles + 180) % 360 - 180) < 25)
    assert np.isinf(four.scan.ranges[side]).all()
    assert sorted(set(four.level.levels[:4].tolist())) == [42, 70]


def test_the_compiled_and_the_readable_paths_agree_with_levels_and_sectors() -> None:
    img, cal = _frame(dim_right=0.7)
    for sectors in (1, 3):
        for s_max in (255, 120):
            p = VisionParams(exposure="levels", exposure_sectors=sectors, s_max=s_max)
            fast = Vision(cal, p).process(_scaled(img, 0.8))
            label = Vision(cal, p.replace(filter="label")).process(_scaled(img, 0.8))
            np.testing.assert_array_equal(fast.scan.ranges, label.scan.ranges)
            np.testing.assert_array_equal(fast.obstacle_roi, label.obstacle_roi)


def test_a_frame_too_dark_still_says_so() -> None:
    img, cal = _frame()
    res = Vision(cal, VisionParams(exposure="levels")).process(_scaled(img, 0.3))
    assert not res.ok and "dark" in res.problem and np.isinf(res.scan.ranges).all()


def _gamma(img, g):
    return np.clip(np.rint(255.0 * (img / 255.0) ** g), 0, 255).astype(np.uint8)


def test_with_the_setups_levels_a_light_body_keeps_the_level_in_place_under_a_gamma_curve() -> None:
    """A light grey body (V 90, lighter than the black level 70) and a grey patch of floor clutter
    (V 80: no obstacle). With the levels measured at setup (B0 90, F0 125), under gamma 1.5 (B 53,
    F 87) the curve's gamma is ln(87 / 53) / ln(125 / 90) = 1.51 and the level 87 (70 / 125)^1.51 = 36
    (70 taken through the same curve: 36.7), and the patch (45) stays floor. Without them the body is
    no black reference and the floor alone scales the level to 70 x 87 / 125 = 49: the patch turns black."""
    img, cal = _frame()
    v, u = np.mgrid[0 : CAL.image_height, 0 : CAL.image_width]
    img[np.hypot(u - CAL.cx, v - CAL.cy) <= 50] = (90, 90, 90)
    a = np.linspace(np.radians(150), np.radians(210), 100)
    pts = np.concatenate([np.column_stack([0.7 * np.cos(a), 0.7 * np.sin(a)]),
                          np.column_stack([1.3 * np.cos(a[::-1]), 1.3 * np.sin(a[::-1])])])
    cv2.fillPoly(img, [np.rint(CAL.floor_to_pixel(pts) * 16).astype(np.int32)], (80, 80, 80), cv2.LINE_8, shift=4)
    p = VisionParams(exposure="levels")
    with_levels = cal.with_self_mask(cal.self_mask.replace(black_level=90.0, floor_level=125.0))
    base = Vision(with_levels, p).process(img)
    assert base.threshold == 70  # at the setup's light: the floor rule's level, v_max
    dark = Vision(with_levels, p).process(_gamma(img, 1.5))
    b, f = round(255 * (90 / 255) ** 1.5), round(255 * (125 / 255) ** 1.5)  # 53, 87
    assert dark.level.black == b and dark.level.floor == (f,)
    assert dark.threshold == round(f * (70 / 125) ** (np.log(f / b) / np.log(125 / 90)))  # 36
    np.testing.assert_array_equal(np.isfinite(dark.scan.ranges), np.isfinite(base.scan.ranges))
    np.testing.assert_allclose(dark.scan.ranges[np.isfinite(base.scan.ranges)], base.scan.ranges[np.isfinite(base.scan.ranges)])
    old = Vision(cal, p).process(_gamma(img, 1.5))  # no setup levels
    assert old.threshold == round(70 * f / 125)  # 49
    behind = np.abs((np.degrees(old.scan.angles) + 180) % 360 - 180) > 155
    assert np.all(old.scan.ranges[behind] < 0.75) and np.isinf(dark.scan.ranges[behind]).all()


def _floor_level_numpy(hist, percentile):
    """The floor's level as a cumulative-sum search (the numpy reading of kernels.floor_level)."""
    c = np.cumsum(hist)
    return 0.0 if c[-1] <= 0 else float(np.searchsorted(c, c[-1] * percentile / 100.0))


def _levels_numpy(hist, body_v, p, setup_black, setup_floor):
    """The "levels" rule of ``black_level``'s docstring in whole-array numpy steps, from the body's
    samples' V ``body_v`` themselves (their percentile by np.partition): (levels (256,), threshold,
    black, floors), the reference the compiled ``kernels.levels_pass`` is held to, bit for bit."""
    k = hist.shape[0]
    whole = _floor_level_numpy(hist.sum(axis=0), p.floor_percentile)
    floors = np.array([_floor_level_numpy(h, p.floor_percentile) if h.sum() >= 64 else whole for h in hist]) if k > 1 \
        else np.array([whole])
    if body_v.size:
        i = int(p.black_percentile / 100.0 * (body_v.size - 1))
        black = float(np.partition(body_v, i)[i])
        mid = float(np.sort(floors)[k // 2])
        if setup_floor > setup_black > 0 and mid > black > 0:
            gamma = min(max(math.log(mid / black) / math.log(setup_floor / setup_black), 0.3), 3.0)
            t = floors * (p.v_max * setup_floor / p.floor_reference / setup_floor) ** gamma
        else:
            frac = (p.v_max - p.black_reference) / (p.floor_reference - p.black_reference)
            expected = p.black_reference * mid / p.floor_reference
            ref = expected if black > 2.0 * expected else black
            t = ref + frac * (floors - ref)
        thr = np.clip(np.rint(np.minimum(t, floors - 1.0)), 1, 254).astype(np.uint8)
    else:
        black, thr = math.nan, np.full(k, p.v_max, dtype=np.uint8)
    levels = np.full(256, thr[-1], dtype=np.uint8)
    levels[:k] = thr
    return levels, float(np.sort(thr)[k // 2]), black, floors


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), sectors=st.sampled_from([1, 2, 3, 5]), setup=st.booleans(),
       n_body=st.sampled_from([0, 1, 7, 500]), body_hi=st.integers(1, 255), v_max=st.integers(1, 200),
       q_floor=st.floats(1.0, 99.0), q_black=st.floats(0.0, 100.0))
def test_the_compiled_levels_rule_is_the_numpy_reading_bit_for_bit(seed, sectors, setup, n_body, body_hi, v_max,
                                                                    q_floor, q_black) -> None:
    """Random free-pixel histograms per sector (some sparse: fewer than 64 pixels) and body samples
    (none, few, a light or a dark body), with and without the setup's levels."""
    rng = np.random.default_rng(seed)
    hist = np.stack([np.bincount(rng.integers(rng.integers(0, 128), 256, rng.choice([0, 30, 2000])), minlength=256)
                     for _ in range(sectors)]).astype(np.int64)
    body_v = rng.integers(0, body_hi + 1, n_body)
    body_hist = np.bincount(body_v, minlength=256).astype(np.int64)
    p = VisionParams(exposure="levels", v_max=v_max, floor_percentile=q_floor, black_percentile=q_black,
                     black_reference=float(min(v_max, 100) - 1) / 2, floor_reference=150.0)
    sb, sf = (float(rng.uniform(5, 100)), float(rng.uniform(101, 250))) if setup else (0.0, 0.0)
    want = _levels_numpy(hist, body_v, p, sb, sf)
    got = vk.levels_pass(hist, body_hist, n_body > 0, p.floor_percentile, p.black_percentile, p.v_max,
                         p.floor_reference, p.black_reference, sb, sf)
    np.testing.assert_array_equal(got[0], want[0])
    assert got[1] == want[1]
    assert got[2] == want[2] or (math.isnan(got[2]) and math.isnan(want[2]))
    np.testing.assert_array_equal(got[3], want[3])
    for h in hist:
        assert vk.floor_level(h, q_floor) == _floor_level_numpy(h, q_floor)
