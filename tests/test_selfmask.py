"""The robot's own pixels: the self-mask in the calibration, the tools that make it (against the
renderer's labels), scan lines that respect it (against analytic outlines and drawn scenes)."""

import dataclasses

import cv2
import numpy as np
import pytest

from omnilab.camera.model import Calibration, SelfMask, load_calibration
from omnilab.camera.selfmask import (
    MaskOptions,
    body_end_radius,
    body_hull,
    check_mask,
    distinct_views,
    edit_mask,
    iou,
    learn_floor,
    mask_cues,
    mask_from_frames,
    mask_from_polygons,
    ray_body,
    setup_camera,
    thin_structures,
)
from omnilab.params import ParamsError
from omnilab.scan import Scan, line_angles
from omnilab.sim.camera_presets import realistic_calibration, realistic_options, setup_frames
from omnilab.sim.render import Label, OmniCamera
from omnilab.vision.stage import Vision, VisionParams, process_frame

CAL = load_calibration()
CARPET_BGR = (50, 125, 46)
BLACK_BGR = (25, 25, 25)


def _carpet(cal: Calibration = CAL) -> np.ndarray:
    img = np.full((cal.image_height, cal.image_width, 3), CARPET_BGR, np.uint8)
    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    img[np.hypot(u - cal.cx, v - cal.cy) > cal.outer_radius_px] = (8, 8, 8)  # outside the mirror
    return img


def _noisy_carpet(cal: Calibration, rng: np.random.Generator) -> np.ndarray:
    """The carpet with each pixel's brightness scaled by a uniform 0.9-1.1 (its texture)."""
    img = _carpet(cal).astype(float) * rng.uniform(0.9, 1.1, (cal.image_height, cal.image_width, 1))
    return np.clip(img, 0, 255).astype(np.uint8)


def _blob_gain(cal: Calibration, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 1) a brightness gain of 0.5-1.5 in 8 px blobs: the carpet's texture as a view sees it
    (per-pixel noise is blurred away as sensor noise)."""
    coarse = rng.uniform(0.5, 1.5, (cal.image_height // 8 + 2, cal.image_width // 8 + 2)).astype(np.float32)
    return cv2.resize(coarse, None, fx=8, fy=8, interpolation=cv2.INTER_LINEAR)[: cal.image_height, : cal.image_width, None]


def _floor_sector(img, cal, d0, d1, a0, a1, colour=BLACK_BGR):
    a = np.linspace(a0, a1, 200)
    pts = np.concatenate([np.column_stack([d0 * np.cos(a), d0 * np.sin(a)]),
                          np.column_stack([d1 * np.cos(a[::-1]), d1 * np.sin(a[::-1])])])
    px = cal.floor_to_pixel(pts)
    cv2.fillPoly(img, [np.rint(px * 16).astype(np.int32)], colour, lineType=cv2.LINE_8, shift=4)


def _ellipse_mask(cal, centre, axes, angle):
    """An ellipse as a mask and its analytic boundary (a function of the image angle -> radius
    from the image centre where a ray leaves the ellipse)."""
    m = np.zeros(cal.shape, np.uint8)
    cv2.ellipse(m, (int(round(centre[0] * 16)), int(round(centre[1] * 16))),
                (int(round(axes[0] * 16)), int(round(axes[1] * 16))), np.degrees(angle), 0, 360, 1, -1,
                lineType=cv2.LINE_8, shift=4)
    ca, sa = np.cos(angle), np.sin(angle)

    def exit_radius(psi):
        # ray p = c0 + t d from the image centre c0, ellipse ((R^T (p - c)) / axes)^2 = 1
        d = np.stack([np.cos(psi), np.sin(psi)], -1)
        o = np.array([cal.cx - centre[0], cal.cy - centre[1]])
        rot = np.array([[ca, sa], [-sa, ca]])
        dl, ol = d @ rot.T, rot @ o
        a = (dl[:, 0] / axes[0]) ** 2 + (dl[:, 1] / axes[1]) ** 2
        b = 2 * (dl[:, 0] * ol[0] / axes[0] ** 2 + dl[:, 1] * ol[1] / axes[1] ** 2)
        c = (ol[0] / axes[0]) ** 2 + (ol[1] / axes[1]) ** 2 - 1
        return (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)

    return m.astype(bool), exit_radius


# -- the mask in the calibration ----------------------------------------------------------------

def test_mask_round_trips_through_the_calibration_file(tmp_path) -> None:
    m = np.zeros(CAL.shape, bool)
    m[200:260, 280:330] = True
    cal = CAL.with_self_mask(m)
    path = cal.save(tmp_path / "cal.json")
    back = Calibration.load(path)
    assert back == cal
    np.testing.assert_array_equal(back.self_mask.array(), m)
    assert back.self_mask.version == 1
    # a file without the field still loads (no mask) and old files stay valid
    data = cal.to_dict()
    del data["self_mask"]
    assert Calibration.from_dict(data).self_mask is None


def test_wrong_size_damaged_and_unknown_version_masks_are_refused(tmp_path) -> None:
    small = SelfMask.from_array(np.zeros((480, 640), bool))
    with pytest.raises(ParamsError, match="self_mask is 640x480 px but the calibration is for 659x493"):
        CAL.with_self_mask(small)
    d = CAL.with_self_mask(np.eye(493, 659, dtype=bool)).to_dict()
    bad = dict(d, self_mask=dict(d["self_mask"], sha256="0" * 64))
    with pytest.raises(ParamsError, match="sha256 does not match"):
        Calibration.from_dict(bad)
    with pytest.raises(ParamsError, match="version 2 is not supported"):
        Calibration.from_dict(dict(d, self_mask=dict(d["self_mask"], version=2)))
    with pytest.raises(ParamsError, match="not valid base64|not a single-channel PNG"):
        Calibration.from_dict(dict(d, self_mask=dict(d["self_mask"], png="@@@")))


def test_calibrations_that_see_no_floor_are_refused_with_a_clear_message() -> None:
    # horizon inside the body: refused when built or loaded
    with pytest.raises(ParamsError, match="sees no floor: the horizon"):
        Calibration(f_px=60.0)
    with pytest.raises(ParamsError, match="sees no floor"):
        Calibration.from_dict(CAL.to_dict() | {"inner_radius_px": 215.0, "outer_radius_px": 230.0})
    # max_range's image radius inside the body: refused by the vision stage, not an IndexError
    cal = CAL.replace(inner_radius_px=float(CAL.radius_for_floor_distance(1.0)) + 1.0)
    with pytest.raises(ValueError, match="no floor within max_range 1 m"):
        Vision(cal, VisionParams(max_range=1.0))


# -- making a mask -------------------------------------------------------------------------------

def test_mask_from_moving_frames_matches_the_renderers_body_labels() -> None:
    """Twelve frames of the realistic camera at different places and headings: the pixels that
    stay put are the robot's own; compared with the renderer's BODY and MOUNT labels."""
    cal = realistic_calibration()
    frames = setup_frames(cal, realistic_options(seed=3), n_frames=12, layout_seed=4)
    truth = OmniCamera(cal, __import__("omnilab.sim.field", fromlist=["x"]).generate_layout(4),
                       realistic_options(seed=3)).robot_mask()
    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    disc = np.hypot(u - cal.cx, v - cal.cy) <= cal.outer_radius_px
    mask = mask_from_frames(frames, cal)
    assert iou(mask, truth & disc) >= 0.95


def test_setup_finds_rim_centre_and_mask_when_the_disc_overflows_the_frame() -> None:
    cal = realistic_calibration()
    h = cal.image_height
    assert cal.cy - cal.outer_radius_px < 0 and cal.cy + cal.outer_radius_px > h  # overflows
    frames = setup_frames(cal, realistic_options(seed=5), n_frames=12, layout_seed=6)
    setup = setup_camera(frames, load_calibration())  # start from the wrong centre and radii
    new = setup.calibration
    assert abs(new.cx - cal.cx) < 1.0 and abs(new.cy - cal.cy) < 1.0
    assert abs(setup.rim[2] - cal.outer_radius_px) < 1.5
    labels = OmniCamera(cal, __import__("omnilab.sim.field", fromlist=["x"]).generate_layout(6),
                        realistic_options(seed=5)).render(
        __import__("omnilab.geometry", fromlist=["Pose2"]).Pose2(0.0, 0.0, 0.0)).labels
    robot = np.isin(labels, (Label.BODY, Label.MOUNT))
    v, u = np.mgrid[0:h, 0 : cal.image_width]
    disc = np.hypot(u - new.cx, v - new.cy) <= new.outer_radius_px
    assert iou(new.self_mask.array(), robot & disc) >= 0.95
    # every scan line of the new camera starts inside the body: inner radius below the body's edge
    assert new.inner_radius_px < 40


def test_polygons_and_edits() -> None:
    square = np.array([[10.0, 10.0], [20.0, 10.0], [20.0, 20.0], [10.0, 20.0]])
    m = mask_from_polygons((40, 40), [square], [(np.array([[0.0, 30.0], [39.0, 30.0]]), 3.0)])
    assert m[15, 15] and not m[5, 5]
    assert m[29:32, 20].all() and not m[27, 20] and not m[33, 20]  # a 3 px wide strut
    assert 90 <= m[5:25, 5:25].sum() <= 140  # the square: ~11 x 11 px
    e = edit_mask(m, add=[np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]])], remove=[square])
    assert e[1, 4] and not e[15, 15] and e[30, 20]
    with pytest.raises(ValueError, match="polygon needs"):
        mask_from_polygons((40, 40), [np.zeros((2, 2))])


# -- scan lines that respect the mask ------------------------------------------------------------

def test_start_radius_per_line_is_where_the_body_outline_ends() -> None:
    """An off-centre elliptical body, larger than inner_radius_px on one side: each line starts
    where the ray leaves the ellipse (analytic), to a pixel."""
    centre, axes, tilt = (CAL.cx + 9.0, CAL.cy - 5.0), (70.0, 48.0), 0.4
    m, exit_radius = _ellipse_mask(CAL, centre, axes, tilt)
    cal = CAL.replace(inner_radius_px=20.0).with_self_mask(m)
    geom = Vision(cal, VisionParams(mask_margin_px=0)).geometry
    psi = cal.image_angle(geom.lines.angles)
    expect = exit_radius(psi)
    assert np.all(np.abs(geom.start_radius_px - expect) < 1.3), np.abs(geom.start_radius_px - expect).max()
    assert np.all(geom.line_usable) and geom.coverage_problem == ""
    np.testing.assert_allclose(geom.start_distance, cal.floor_distance(geom.start_radius_px), rtol=0.03)


def test_start_radii_follow_the_rendered_body_labels() -> None:
    """The realistic camera's own body labels as the mask: each line's start radius is where a
    fine march along the line's ray leaves the labelled body (an independent dense sampling)."""
    cal = realistic_calibration()
    cam = OmniCamera(cal, __import__("omnilab.sim.field", fromlist=["x"]).generate_layout(1), realistic_options(seed=1))
    body = cam.robot_mask()
    vcal = cal.with_self_mask(body)
    geom = Vision(vcal, VisionParams(mask_margin_px=0)).geometry
    psi = vcal.image_angle(geom.lines.angles)
    r = np.arange(cal.inner_radius_px, 200.0, 0.05)
    u = np.rint(cal.cx + np.cos(psi)[:, None] * r).astype(int)
    v = np.rint(cal.cy + np.sin(psi)[:, None] * r).astype(int)
    on = body[v, u]
    first_off = np.argmax(~on, axis=1)
    expect = r[first_off]
    ok = geom.line_usable
    assert ok.sum() >= 110
    assert np.median(np.abs(geom.start_radius_px[ok] - expect[ok])) < 0.6
    assert np.all(np.abs(geom.start_radius_px[ok] - expect[ok]) < 1.5)


def test_a_strut_crossed_by_a_line_still_reports_the_obstacle_behind_it() -> None:
    cal = CAL
    img = _carpet(cal)
    _floor_sector(img, cal, 1.5, 2.3, -0.3, 0.3)  # a box straight ahead at 1.5 m
    # a dark strut: a straight band across the image in front, between the robot and the box
    p0, p1 = cal.floor_to_pixel([[1.0, -1.2], [1.0, 1.2]])
    cv2.line(img, tuple(np.int32(p0)), tuple(np.int32(p1)), BLACK_BGR, 4)
    strut = np.zeros(cal.shape, np.uint8)
    cv2.line(strut, tuple(np.int32(p0)), tuple(np.int32(p1)), 1, 4)
    params = VisionParams(min_blob_px=20)
    blind = process_frame(img, cal, params).scan
    front = np.abs(blind.angles) < 0.2
    assert np.all(blind.ranges[front] < 1.2)  # without a mask: stopped by the strut
    masked = process_frame(img, cal.with_self_mask(strut.astype(bool)), params).scan
    assert np.all(np.abs(masked.ranges[front] - 1.5) < 0.05), masked.ranges[front]
    assert masked.all_usable
    # lines that see nothing behind the strut see nothing (not the strut)
    side = (np.abs(masked.angles) > 0.45) & (np.abs(masked.angles) < 0.8)
    assert np.all(np.isinf(masked.ranges[side]))


def test_an_obstacle_hidden_under_a_strut_is_reported_where_the_hidden_stretch_begins() -> None:
    cal = CAL
    img = _carpet(cal)
    _floor_sector(img, cal, 1.0, 2.0, -0.3, 0.3)  # its near edge at 1.0 m lies under the cable
    y = np.linspace(-1.2, 1.2, 100)
    curve = np.rint(cal.floor_to_pixel(np.column_stack([np.full_like(y, 1.0), y])) * 16).astype(np.int32)
    strut = np.zeros(cal.shape, np.uint8)
    cv2.polylines(strut, [curve], False, 1, 6, lineType=cv2.LINE_8, shift=4)  # a cable along x = 1 m
    img[strut.astype(bool)] = BLACK_BGR
    scan = process_frame(img, cal.with_self_mask(strut.astype(bool)), VisionParams(min_blob_px=20, mask_margin_px=0)).scan
    front = np.abs(scan.angles) < 0.2
    res = cal.floor_resolution(1.0)
    assert np.all(scan.ranges[front] <= 1.0 + res)  # never beyond the true edge
    assert np.all(scan.ranges[front] >= 1.0 - 5 * res)  # at most the strut's width nearer


def test_lines_along_the_rod_are_unusable_never_blocked_and_wide_gaps_flag_the_frame() -> None:
    cal = CAL.replace(inner_radius_px=20.0)
    rod = np.zeros(cal.shape, np.uint8)
    end = np.array([cal.cx, cal.cy]) + 240 * np.array([np.cos(cal.image_angle(0.0)), np.sin(cal.image_angle(0.0))])
    cv2.line(rod, (int(cal.cx), int(cal.cy)), tuple(np.int32(end)), 1, 5)
    disc = np.zeros(cal.shape, np.uint8)
    cv2.circle(disc, (int(cal.cx), int(cal.cy)), 45, 1, -1)
    mask = (rod | disc).astype(bool)
    img = _carpet(cal)
    img[rod.astype(bool)] = BLACK_BGR
    img[disc.astype(bool)] = BLACK_BGR
    res = process_frame(img, cal.with_self_mask(mask), VisionParams(min_blob_px=20))
    assert res.ok, res.problem
    sc = res.scan
    assert not sc.usable[0] and sc.usable.sum() >= sc.n - 3
    assert np.all(np.isinf(sc.ranges))  # nothing blocked, not even along the rod
    # a quarter of the view hidden: the frame is flagged and not driven on
    wedge = np.zeros(cal.shape, np.uint8)
    cv2.ellipse(wedge, (int(cal.cx), int(cal.cy)), (260, 260), 0, 80, 170, 1, -1)
    res2 = process_frame(_carpet(cal), cal.with_self_mask(mask | wedge.astype(bool)), VisionParams(min_blob_px=20))
    assert not res2.ok and "without usable floor" in res2.problem


def test_planners_see_unusable_lines_as_no_freer_than_their_neighbours() -> None:
    ranges = np.full(12, np.inf)
    ranges[[2, 5]] = [1.0, 2.0]
    usable = np.ones(12, bool)
    usable[[3, 4, 11]] = False
    sc = Scan(angles=line_angles(12), ranges=ranges, boundary=np.full(12, np.inf), usable=usable)
    p = sc.for_planning()
    assert p.all_usable
    np.testing.assert_array_equal(p.ranges[[3, 4]], [1.0, 1.0])  # nearer of lines 2 and 5
    assert np.isinf(p.ranges[11])  # neighbours 10 and 0 see nothing
    full = Scan.from_ranges(ranges)
    assert full.for_planning() is full  # all usable: unchanged
    with pytest.raises(ValueError, match="usable"):
        Scan(angles=sc.angles, ranges=ranges, boundary=ranges, usable=np.ones(5, bool))


def test_masked_pixels_are_never_obstacles_on_realistic_frames() -> None:
    """Realistic frames of an empty field: no line is blocked by the body, the rod or the struts."""
    from omnilab.sim.field import Layout, generate_layout

    cal = realistic_calibration()
    empty = dataclasses.replace(generate_layout(0), centers=np.zeros((0, 2)), yaw=np.zeros(0))
    assert isinstance(empty, Layout)
    cam = OmniCamera(cal, empty, realistic_options(seed=2))
    vis = Vision(cal.with_self_mask(cam.robot_mask()), VisionParams(stop_at_boundary=True))
    from omnilab.geometry import Pose2

    for k, pose in enumerate([Pose2(-1.0, 0.0, 0.0), Pose2(0.5, 0.4, 2.0), Pose2(1.2, -0.5, -1.0)]):
        res = vis.process(cam.render(pose, time=float(k)).image)
        assert res.ok, res.problem
        assert np.all(np.isinf(res.scan.ranges)), np.flatnonzero(np.isfinite(res.scan.ranges))


def test_an_obstacle_reaching_under_the_bodys_image_is_reported_at_the_robots_reach() -> None:
    """The body's image hides the floor out to its edge; a box already there where the body ends
    may reach in under it: reported at body_range, not at the body's edge."""
    centre, axes = (CAL.cx, CAL.cy), (66.0, 66.0)  # a round body of 66 px: floor hidden to ~0.43 m
    m, exit_radius = _ellipse_mask(CAL, centre, axes, 0.0)
    cal = CAL.replace(inner_radius_px=20.0).with_self_mask(m)
    edge = float(cal.floor_distance(66.0))
    img = _carpet(cal)
    img[m] = (120, 120, 130)
    _floor_sector(img, cal, 0.30, 1.2, -0.3, 0.3)  # its foot at 0.30 m lies under the body's image
    _floor_sector(img, cal, edge + 0.25, 1.4, 1.2, 1.8)  # another one in plain view beyond the edge
    scan = process_frame(img, cal, VisionParams(min_blob_px=20, body_range=0.22, mask_margin_px=0)).scan
    front = np.abs(scan.angles) < 0.2
    assert np.allclose(scan.ranges[front], 0.22)
    left = (scan.angles > 1.3) & (scan.angles < 1.7)
    assert np.all(np.abs(scan.ranges[left] - (edge + 0.25)) < 0.02)


def _strut_band(cal, p0_floor, p1_floor, width_px):
    """A dark band ``width_px`` wide along the image of the floor segment p0-p1 (a strut or a
    cable seen over the floor), as a bool mask."""
    t = np.linspace(0.0, 1.0, 100)[:, None]
    pts = cal.floor_to_pixel((1 - t) * np.asarray(p0_floor, float) + t * np.asarray(p1_floor, float))
    m = np.zeros(cal.shape, np.uint8)
    cv2.polylines(m, [np.rint(pts * 16).astype(np.int32)], False, 1, width_px, lineType=cv2.LINE_8, shift=4)
    return m.astype(bool)


def test_a_strut_cutting_a_sliver_off_a_box_still_reports_the_boxs_near_edge() -> None:
    cal = CAL
    img = _carpet(cal)
    _floor_sector(img, cal, 1.0, 1.8, -0.25, 0.25)  # a box ahead, its near edge at 1.0 m
    # a strut across it at 1.1 m: the sliver between 1.0 m and the strut is a small blob alone
    strut = _strut_band(cal, [1.1, -1.0], [1.1, 1.0], 5)
    img[strut] = BLACK_BGR
    params = VisionParams(min_blob_px=300, mask_margin_px=0)
    masked = cal.with_self_mask(strut)
    res = process_frame(img, masked, params)
    front = np.abs(res.scan.angles) < 0.15
    res_px = cal.floor_resolution(1.0)
    # the strut joins the sliver to the rest of the box: the near edge itself is reported
    assert np.all(np.abs(res.scan.ranges[front] - 1.0) <= 2 * res_px), res.scan.ranges[front]
    assert not res.behind_mount[front].any()  # seen directly on the sliver, not guessed past the strut
    # without the bridge the sliver is noise: the box is first seen past the strut
    alone = process_frame(img, masked, params.replace(bridge_px=0, behind_mount="seen")).scan
    assert np.all(alone.ranges[front] > 1.1), alone.ranges[front]


def test_a_strut_beside_one_black_speck_joins_nothing() -> None:
    cal = CAL
    img = _carpet(cal)
    strut = _strut_band(cal, [1.0, -1.0], [1.0, 1.0], 5)
    img[strut] = BLACK_BGR
    # a speck of noise (about 40 px) touching the strut's far side only
    _floor_sector(img, cal, 1.0, 1.1, -0.04, 0.04)
    res = process_frame(img, cal.with_self_mask(strut), VisionParams(min_blob_px=100, mask_margin_px=0))
    assert np.all(np.isinf(res.scan.ranges))  # still noise: nothing across the strut to join
    assert res.blobs.n_kept == 0


def test_an_edge_hidden_by_a_strut_is_estimated_from_the_neighbouring_lines() -> None:
    cal = CAL
    img = _carpet(cal)
    # a box with a straight near edge on x = 1.2 m, from y = -0.5 to 0.5 m
    y = np.linspace(-0.5, 0.5, 200)
    outline = np.concatenate([np.column_stack([np.full_like(y, 1.2), y]), np.column_stack([np.full_like(y, 1.9), y[::-1]])])
    cv2.fillPoly(img, [np.rint(cal.floor_to_pixel(outline) * 16).astype(np.int32)], BLACK_BGR, lineType=cv2.LINE_8,
                 shift=4)
    # a short strut crossing the edge obliquely near the front: it hides the edge on a few lines only
    strut = _strut_band(cal, [1.05, -0.06], [1.35, 0.06], 5)
    img[strut] = BLACK_BGR
    masked = cal.with_self_mask(strut)
    params = VisionParams(min_blob_px=50, mask_margin_px=0)
    res = process_frame(img, masked, params)
    assert res.behind_mount is not None and res.behind_mount.any()
    est = res.mount_estimated
    assert est.any()
    truth = 1.2 / np.cos(res.scan.angles[est])  # the edge along each such line
    res_px = cal.floor_resolution(1.2)
    assert np.all(np.abs(res.scan.ranges[est] - truth) <= 2 * res_px), (res.scan.ranges[est], truth)
    # the conservative form reports those lines where the strut's hidden stretch begins: nearer
    near = process_frame(img, masked, params.replace(behind_mount="nearest")).scan
    assert np.all(near.ranges[est] < truth - 2 * res_px)
    assert np.all(near.ranges[est] <= res.scan.ranges[est])


def test_mount_bridges_pair_the_two_sides_of_a_thin_band_and_skip_a_wide_body() -> None:
    from omnilab.vision.stage import mount_bridges
    h, w = 40, 60
    robot = np.zeros((h, w), bool)
    robot[:, 20:25] = True  # a band 5 px wide: columns 20-24
    robot[5:35, 40:58] = True  # a block 18 px wide: wider than the bridge limit
    region = ~robot
    at, a, b = mount_bridges(robot, region, 8)
    r, c = np.divmod(at, w)
    ar, ac = np.divmod(a, w)
    br, bc = np.divmod(b, w)
    band = (c >= 20) & (c <= 24)
    assert band.sum() == 5 * h  # every band pixel bridges
    # across the band: one side at column 19, the other at 25, on the pixel's own row
    assert set(zip(ac[band], bc[band])) <= {(19, 25), (25, 19)}
    assert np.array_equal(ar[band], r[band]) and np.array_equal(br[band], r[band])
    # the block is more than 8 px across every way: none of its pixels bridges
    assert not ((c >= 40) & (c <= 57)).any()


# -- the cues and the checks (issue 21: frames of a robot we did not build) ----------------------

def _foreign_camera():
    """A robot unlike the realistic preset's: a 480 x 480 frame that the mirror disc overflows on
    all sides, a large irregular body, a wide rod, four struts, a nearly uniform carpet."""
    base = load_calibration()
    cal = dataclasses.replace(base, image_width=480, image_height=480, cx=236.0, cy=243.0, outer_radius_px=262.0,
                              inner_radius_px=30.0)
    opts = dataclasses.replace(realistic_options(seed=2, camera_seed=21), body_radius_px=70.0, body_irregularity=0.3,
                               struts=4, strut_width_px=6.0, rod_width_px=8.0, carpet_texture=0.03)
    return cal, opts


def _noisy(img, rng, std=3.0):
    return np.clip(img + rng.normal(0.0, std, img.shape), 0, 255).astype(np.uint8)


def _scores(mask, truth, cal):
    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    disc = np.hypot(u - cal.cx, v - cal.cy) <= cal.outer_radius_px - 3
    body, floor = truth & disc, disc & ~truth
    return (mask & body).sum() / body.sum(), (mask & floor).sum() / floor.sum()


def test_a_pair_of_identical_frames_with_noise_is_one_view() -> None:
    cal = realistic_calibration()
    frames = setup_frames(cal, realistic_options(seed=3), n_frames=3, layout_seed=4)
    rng = np.random.default_rng(1)
    stack = [frames[0], _noisy(frames[0], rng), frames[1], _noisy(frames[1], rng, 4.0), frames[2]]
    np.testing.assert_array_equal(distinct_views(stack), [0, 0, 2, 2, 4])
    # auto exposure changing between the two copies does not make them two views
    brighter = np.clip(frames[2].astype(float) * 1.2, 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(distinct_views([frames[2], brighter, frames[0]]), [0, 0, 2])


def test_setup_on_a_foreign_robot_covers_the_body_and_counts_duplicates_once() -> None:
    cal, opts = _foreign_camera()
    frames = setup_frames(cal, opts, n_frames=8, layout_seed=31, seed=4)
    truth = OmniCamera(cal, __import__("omnilab.sim.field", fromlist=["x"]).generate_layout(31), opts).robot_mask()
    rng = np.random.default_rng(0)
    frames = frames[:3] + [_noisy(frames[2], rng)] + frames[3:6] + [_noisy(frames[5], rng)] + frames[6:]
    start = dataclasses.replace(cal, cx=240.0, cy=240.0, inner_radius_px=45.0)  # a guess, as a user would start
    setup = setup_camera(frames, start)
    assert setup.cues.n_views == 8 and "near-duplicates: 3=2, 7=6" in setup.cues.report()[0]
    cover, floor = _scores(setup.mask, truth, cal)
    assert cover >= 0.95 and floor <= 0.02, (cover, floor)
    assert setup.ok and not setup.warnings, setup.report()
    assert setup.calibration.inner_radius_px > 30  # the body's nearest edge, not collapsed


def test_frames_from_two_sessions_are_named_and_the_largest_is_set_up() -> None:
    cal, opts = _foreign_camera()
    other = dataclasses.replace(cal, cx=cal.cx + 25, cy=cal.cy + 20)  # the camera remounted
    frames = setup_frames(cal, opts, n_frames=6, layout_seed=31, seed=4) + setup_frames(other, opts, 4, 32, 5)
    setup = setup_camera(frames, dataclasses.replace(cal, cx=240.0, cy=240.0))
    np.testing.assert_array_equal(setup.sessions, [0] * 6 + [1] * 4)
    (w,) = [w for w in setup.warnings if "more than one recording session" in w]
    assert "session 1: frames 0, 1, 2, 3, 4, 5 (rim centre (236, 243) px)" in w
    assert "session 2: frames 6, 7, 8, 9 (rim centre (261, 263) px)" in w
    assert abs(setup.calibration.cx - cal.cx) < 1 and abs(setup.calibration.cy - cal.cy) < 1
    truth = OmniCamera(cal, __import__("omnilab.sim.field", fromlist=["x"]).generate_layout(31), opts).robot_mask()
    cover, floor = _scores(setup.mask, truth, cal)
    assert cover >= 0.95 and floor <= 0.02, (cover, floor)


def test_frames_whose_rims_all_disagree_are_refused_unless_the_rim_is_kept() -> None:
    """Four frames, the camera remounted before each (rim centres 25 px apart: no 3 frames agree):
    refused, naming the four centres; with the rim given (keep_rim) the calibration's rim is used
    as it is and the frames are one session."""
    cal, opts = _foreign_camera()
    frames = []
    for k in range(4):
        moved = dataclasses.replace(cal, cx=cal.cx + 25 * k, cy=cal.cy + 20 * (k % 2))
        frames += setup_frames(moved, opts, n_frames=1, layout_seed=31, seed=4 + k)
    setup = setup_camera(frames, dataclasses.replace(cal, cx=240.0, cy=240.0))
    (p,) = [p for p in setup.problems if "rim fitted on each frame disagrees" in p]
    centres = [(round(cal.cx + 25 * k), round(cal.cy + 20 * (k % 2))) for k in range(4)]
    for (u, v), (fu, fv) in zip(centres, setup.frame_rims[:, :2]):
        assert abs(fu - u) <= 1 and abs(fv - v) <= 1
    assert "--keep-rim" in p and not setup.ok
    kept = setup_camera(frames[:1] * 3, cal, keep_rim=True)
    assert (kept.calibration.cx, kept.calibration.cy, kept.calibration.outer_radius_px) == (cal.cx, cal.cy,
                                                                                              cal.outer_radius_px)
    assert not any("rim" in p for p in kept.problems) and np.isnan(kept.frame_rims).all()


def test_a_mask_reaching_out_wide_from_the_body_is_warned_about_and_a_rod_is_not() -> None:
    """A body disc of 50 px and a sector from it to 0.9 of the outer radius, image angles 30-60 deg
    (a hand holding the camera): the warning names about 30 deg of rays from 30 deg; a rod 5 px wide to
    the rim (about 1 deg of rays at 0.6 of the radius) is no such thing."""
    cal = CAL
    angles = np.linspace(-np.pi, np.pi, 720, endpoint=False)
    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    r, a = np.hypot(u - cal.cx, v - cal.cy), np.degrees(np.arctan2(v - cal.cy, u - cal.cx))
    body = r <= 50
    hand = body | ((a >= 30) & (a < 60) & (r <= 0.9 * cal.outer_radius_px))
    _, warnings = check_mask(hand, cal, body_end_radius(hand, cal.cx, cal.cy, angles, cal.outer_radius_px))
    (w,) = [w for w in warnings if "reaches from the centre" in w]
    # rays along the sector's straight sides leave it early where they round to pixels outside it
    width, start = (float(w.split(k)[1].split(" deg")[0]) for k in ("along ", "from image angle "))
    assert 27 <= width <= 30 and 30 <= start <= 32, w
    rod = body | ((np.abs(v - cal.cy) <= 2) & (u > cal.cx) & (r <= cal.outer_radius_px))
    _, warnings = check_mask(rod, cal, body_end_radius(rod, cal.cx, cal.cy, angles, cal.outer_radius_px))
    assert not any("reaches from the centre" in w for w in warnings)


def test_too_few_views_are_warned_about() -> None:
    cal, opts = _foreign_camera()
    frames = setup_frames(cal, opts, n_frames=3, layout_seed=31, seed=4)
    frames.append(_noisy(frames[1], np.random.default_rng(2)))
    setup = setup_camera(frames, cal)
    assert any("only 3 distinct views among 4 frames" in w for w in setup.warnings)


def test_the_checks_refuse_empty_huge_and_hollow_masks_and_warn_of_a_collapsing_inner_radius() -> None:
    cal = CAL
    angles = np.linspace(-np.pi, np.pi, 720, endpoint=False)

    def check(mask):
        ends = body_end_radius(mask, cal.cx, cal.cy, angles, cal.outer_radius_px)
        return check_mask(mask, cal, ends)

    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    r = np.hypot(u - cal.cx, v - cal.cy)
    body = r <= 50
    assert check(body) == ([], [])
    assert "empty" in check(np.zeros(cal.shape, bool))[0][0]
    (p,), _ = check(r <= 170)  # 28 % of the image
    assert "covers 28% of the image, more than max_share 25%" in p
    (p,), _ = check(body & (r > 8.5))  # a ring: the centre region is not the robot's
    assert "leaves 100% of the centre region" in p
    notch = body & ~((np.abs(v - cal.cy) <= 3) & (u > cal.cx + 10))  # a slot from the body's edge to 10 px
    probs, (w,) = check(notch)
    assert not probs and "inner radius collapses to 10 px" in w
    # the slot's rays: |v - cy| <= 3 px reached by r = 11 px at most 17 deg off the +u axis
    angle = float(w.split("image angle ")[1].split(" deg")[0])
    assert abs(angle) <= 17


def test_rays_and_thin_cues_on_drawn_frames_with_a_known_body() -> None:
    """A drawn carpet with an elliptic body, a straight strut and a dark ring (where the floor meets
    the walls): the rays cue gives the ellipse, also when a box touches it in one view of three;
    the thin cue gives the strut and not the ring."""
    cal = CAL
    body, _ = _ellipse_mask(cal, (cal.cx + 5, cal.cy - 3), (48, 36), 0.4)
    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    r = np.hypot(u - cal.cx, v - cal.cy)
    strut = mask_from_polygons(cal.shape, polylines=[(np.array([[cal.cx - 200, cal.cy + 120],
                                                                 [cal.cx + 200, cal.cy + 60]]), 4.0)]) & (r <= 220)
    ring = (r >= 196) & (r <= 204)
    rng = np.random.default_rng(5)
    views = []
    for k in range(3):
        img = _noisy_carpet(cal, rng)
        img[ring] = BLACK_BGR
        if k == 0:  # a box right beside the body in one view
            _floor_sector(img, cal, 0.25, 0.6, 0.5, 1.0)
        img[strut] = BLACK_BGR
        img[body] = (90, 90, 95)
        views.append(img)
    views = np.stack(views)
    disc = r <= cal.outer_radius_px
    floor = learn_floor(views, disc)
    # the carpet (B, G, R) = (50, 125, 46): hue 120 + 60 (B - R) / (G - R) = 123 deg
    assert floor is not None and abs(floor.hue * 360 / 256 - 123.0) < 3
    rays, _ = ray_body(views, cal.cx, cal.cy, cal.outer_radius_px, floor)
    assert iou(rays & ~strut, body) >= 0.97
    thin, _ = thin_structures(views, disc, (cal.cx, cal.cy), floor.v_median)
    assert (thin & strut).sum() >= 0.9 * (strut & ~body).sum()
    beside = cv2.dilate(strut.astype(np.uint8), np.ones((17, 17), np.uint8)).astype(bool)  # where it crosses the ring
    assert not (thin & ~beside).any()  # nothing of the ring but where the strut crosses it
    assert (thin & ~strut & ~ring).sum() <= 0.05 * strut.sum()


def test_the_rays_cue_goes_on_through_a_blurred_edge_to_where_the_carpets_saturation_is_reached() -> None:
    """A grey disc (90, 90, 90) of radius R = 40 px on the carpet (50, 125, 46), its edge blurred by a
    Gaussian of sigma 4 px: a pixel at radius r is a (1 - a) of carpet and a of body,
    a = 1 - Phi((r - R) / sigma). By hand: the blend's G - R is 79 (1 - a), its V 125 - 35 a, so
    S = 255 * 79 (1 - a) / (125 - 35 a); the carpet's S is 255 * 79 / 125 = 161. The loose floor
    band (S >= 0.4 * 161 = 64) starts where 79 (1 - a) / (125 - 35 a) = 64 / 255: a = 0.678,
    Phi = 0.322, r = R - 0.46 sigma = 38.2 px; S reaches 0.8 of the carpet's where
    125 (1 - a) = 0.8 (125 - 35 a): a = 25 / 97 = 0.258, Phi = 0.742, r = R + 0.65 sigma = 42.6 px."""
    from scipy.special import ndtr

    cal = CAL
    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    rad = np.hypot(u - cal.cx, v - cal.cy)
    a = 1.0 - ndtr((rad - 40.0) / 4.0)
    img = a[..., None] * np.array([90.0, 90.0, 90.0]) + (1 - a[..., None]) * np.array(CARPET_BGR, float)
    img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    img[rad > cal.outer_radius_px] = (8, 8, 8)
    views = np.stack([img] * 3)
    floor = learn_floor(views, rad <= cal.outer_radius_px)
    assert floor is not None and floor.s_min == 64
    _, ends = ray_body(views, cal.cx, cal.cy, cal.outer_radius_px, floor)
    _, loose = ray_body(views, cal.cx, cal.cy, cal.outer_radius_px, floor, edge_saturation=0.0)
    # rays sample whole pixels (up to 0.7 px off the ray's radius) in 0.5 px steps
    assert abs(np.median(ends) - 42.6) <= 0.5 and np.all(np.abs(ends - 42.6) <= 1.2), (ends.min(), ends.max())
    assert abs(np.median(loose) - 38.2) <= 0.5 and np.all(np.abs(loose - 38.2) <= 1.2), (loose.min(), loose.max())


def test_the_rays_cue_goes_past_a_floor_coloured_board_inside_the_camera_ring() -> None:
    """A dark camera ring (radii 22-50 px) around a board of the carpet's own colour (radius 18 px,
    at the centre) on the carpet, 4 views with noise, a box beside the ring in one of them. Along
    every ray the board is a floor-coloured run, but what follows it (the ring) is floor-coloured in
    no view: the body is the whole disc of 50 px (by construction). With 2 views (too few to say what
    never changes) the rays stop on the board as before: the body found is the board's edge at most."""
    cal = CAL
    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    r = np.hypot(u - cal.cx, v - cal.cy)
    ring = (r >= 22) & (r <= 50)
    rng = np.random.default_rng(7)
    views = []
    for k in range(4):
        img = _noisy_carpet(cal, rng)
        if k == 1:  # a box right beside the ring in one view
            _floor_sector(img, cal, 0.25, 0.6, 0.5, 1.0)
        img[ring] = BLACK_BGR
        views.append(img)
    views = np.stack(views)
    floor = learn_floor(views, r <= cal.outer_radius_px)
    assert floor is not None and floor.mask(views[0])[r <= 15].all()  # the board passes for the carpet
    rays, ends = ray_body(views, cal.cx, cal.cy, cal.outer_radius_px, floor)
    assert iou(rays, r <= 50) >= 0.97
    assert abs(np.median(ends) - 50.5) <= 1.0  # the first sample past the ring (0.5 px steps)
    few, few_ends = ray_body(views[[0, 2]], cal.cx, cal.cy, cal.outer_radius_px, floor)
    assert np.median(few_ends) <= 22 and few.sum() <= (r <= 22).sum()


def _hull_of(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: the pixel centres inside the convex hull of ``points`` ((K, 2) u, v), by
    scipy's Qhull and a Delaunay point location (not OpenCV's hull of pixels)."""
    from scipy.spatial import ConvexHull, Delaunay

    hull = points[ConvexHull(points).vertices]
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]]
    return (Delaunay(hull).find_simplex(np.column_stack([u.ravel(), v.ravel()])) >= 0).reshape(shape)


def _plate_body(cal: Calibration):
    """A camera ring (dark disc of 40 px) on a clear plate: two dark tabs 20 px wide reaching to
    52 px from the centre at image angles 90 and 180 deg (below and left), the plate the convex hull
    of ring and tabs. Returns (dark parts, plate = the whole body): the plate between the tabs shows
    the carpet. The hull's outline in closed form: the ring's circle and the lines from the tabs'
    corners tangent to it; by hand the dent between the tabs is at most 52 cos 45 deg + 10 sin 45 deg
    - 40 = 3.8 px deep along the 135 deg ray, within ``hull_px`` 10."""
    cx, cy = cal.cx, cal.cy
    a = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    ring_pts = np.column_stack([cx + 40 * np.cos(a), cy + 40 * np.sin(a)])
    tabs = [np.array([[cx - 10, cy], [cx + 10, cy], [cx + 10, cy + 52], [cx - 10, cy + 52]]),
            np.array([[cx, cy - 10], [cx, cy + 10], [cx - 52, cy + 10], [cx - 52, cy - 10]])]
    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    dark = (np.hypot(u - cx, v - cy) <= 40) | mask_from_polygons(cal.shape, tabs)
    plate = _hull_of(np.concatenate([ring_pts, *tabs]), cal.shape) | dark
    return dark, plate


def test_the_body_hull_spans_a_clear_plates_dent_and_not_a_rods_triangle() -> None:
    """``body_hull`` against Qhull's hull of the drawn outline: ring and tabs give the plate (all
    but the pixels the two rasterisations round differently); a rod 5 px wide from the ring to the
    rim is dropped by the opening (no triangle between rod and ring, only its stub); a dent deeper than
    ``reach_px`` is spanned only to that distance from the body."""
    from scipy.ndimage import distance_transform_edt

    cal = CAL
    dark, plate = _plate_body(cal)
    hull = body_hull(dark, (cal.cx, cal.cy), 8, 10.0)
    assert (hull & plate).sum() >= 0.99 * plate.sum() and (hull & ~plate).sum() <= 0.01 * plate.sum()
    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    ring = np.hypot(u - cal.cx, v - cal.cy) <= 40
    rod = (np.abs(v - cal.cy) <= 2) & (u > cal.cx) & (u < cal.cx + 200)
    with_rod = body_hull(ring | rod, (cal.cx, cal.cy), 8, 10.0)
    # the opening drops the rod; the corners it rounds come back within 8 // 2 + 1 = 5 px of the
    # opened body, so the rod keeps a stub to r = 45 px: by hand its hull with the ring adds the two
    # slivers between the tangents from (45, +-2) px and the circle, about 2 (40 sqrt(45^2 - 40^2)
    # - 40^2 acos(40 / 45)) / 2 + 4 * 5 = 82 px; the hull of ring and whole rod (Qhull) adds thousands
    r = np.hypot(u - cal.cx, v - cal.cy)
    added = with_rod & ~ring
    whole = _hull_of(np.column_stack([u[ring | rod], v[ring | rod]]).astype(float), cal.shape) & ~ring
    assert r[added].max() <= 46.0 and added.sum() <= 2.5 * 82 and whole.sum() > 20 * added.sum()
    # a wide arm (16 px) to 120 px: the hull's triangles beside it are taken only within 10 px of the body
    arm = (np.abs(v - cal.cy) <= 8) & (u > cal.cx) & (u < cal.cx + 120)
    body = ring | arm
    added = body_hull(body, (cal.cx, cal.cy), 8, 10.0) & ~body
    d = distance_transform_edt(~body)
    assert added.any() and d[added].max() <= 10.0 + 1e-9
    full = _hull_of(np.column_stack([u[body], v[body]]).astype(float), cal.shape)
    edge = cv2.dilate(full.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)  # OpenCV fills the edge pixels
    assert not (added & ~edge).any() and (full & ~body & (d <= 9.0) & ~added).sum() <= 0.02 * added.sum()
    assert not body_hull(np.zeros(cal.shape, bool), (cal.cx, cal.cy)).any()


def test_mask_cues_cover_a_body_on_a_clear_plate_through_which_the_carpet_shows() -> None:
    """Three views of a carpet whose texture moves (brightness x U(0.5, 1.5) in blobs of 8 px, new in
    each view: a temporal spread of up to 0.29 x 125 = 36 grey levels), the ring-and-tabs body of ``_plate_body``
    drawn dark, and the plate between the tabs showing the robot's own patch of carpet, which stays
    put (x U(0.98, 1.02): 1.5 grey levels). The rays cue stops at the ring there; the body hull spans
    the plate (against Qhull's), nothing else. With the world moving through the dent as well (the
    same texture there), the dent is no plate and stays out."""
    cal = CAL
    dark, plate = _plate_body(cal)
    dent = plate & ~dark
    near = cv2.dilate(plate.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)

    def views(dent_moves: bool):
        rng = np.random.default_rng(8)
        out = []
        for _ in range(3):
            gain = _blob_gain(cal, rng)
            if not dent_moves:
                gain[dent] = rng.uniform(0.98, 1.02, (int(dent.sum()), 1))
            img = np.clip(_carpet(cal).astype(float) * gain, 0, 255).astype(np.uint8)
            img[dark] = BLACK_BGR
            out.append(img)
        return out

    cues = mask_cues(views(False), cal)
    cover = (cues.mask & plate).sum() / plate.sum()
    # beyond 2 px of the plate: only a few of the hull's edge pixels (OpenCV fills them, rounding out)
    assert cover >= 0.99 and (cues.mask & ~near).sum() <= 0.005 * plate.sum(), cover
    assert (cues.mask & dent).sum() >= 0.99 * dent.sum() and cues.hull.any() and "body hull" in cues.report()[-2]
    assert (cues.rays & dent).sum() <= 0.2 * dent.sum()  # the rays cue alone leaves the dent out
    # the dent is at most 3.8 px deep: the rays cue's blurred-edge step and the closing reach into it
    # by a pixel or two; beyond 2 px of the dark parts it is the hull's alone
    deep = dent & ~cv2.dilate(dark.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    moving = mask_cues(views(True), cal)
    assert (moving.mask & deep).sum() <= 0.1 * deep.sum() and (moving.mask & dark).sum() >= 0.99 * dark.sum()
    without = mask_cues(views(False), cal, dataclasses.replace(MaskOptions(), hull_px=0.0))
    assert (without.mask & deep).sum() <= 0.1 * deep.sum() and not without.hull.any()
    assert (cues.mask & deep).sum() == deep.sum() > 100


REAL = __import__("pathlib").Path(__file__).resolve().parents[1] / "data" / "real" / "omicron_robot"


@pytest.mark.skipif(not any(REAL.glob("frame*.jpg")), reason="the real frames are not in data/real/ (PROVENANCE.md names their sources)")
def test_setup_on_real_frames_of_another_teams_robot_against_the_hand_drawn_body() -> None:
    """Eight JPEG snapshots of another team's robot (data/real/omicron_robot, hand-drawn body and
    floor masks): the stillness cue alone covers a quarter of the body there (JPEG noise, a uniform
    carpet); with the rays cue most of it, and nothing of the floor."""
    import json

    frames = [cv2.imread(str(p)) for p in sorted(REAL.glob("frame*.jpg"))]
    data = json.loads((REAL / "calibration_hyperbola.json").read_text())
    data.pop("distance_model", None)
    setup = setup_camera(frames, Calibration.from_dict(data))
    body = cv2.imread(str(REAL / "body_mask.png"), cv2.IMREAD_GRAYSCALE) > 127
    floor = cv2.imread(str(REAL / "floor_mask.png"), cv2.IMREAD_GRAYSCALE) > 127
    m = setup.mask
    assert (m & body).sum() / body.sum() >= 0.85
    assert (m & floor).sum() / floor.sum() <= 0.02
    assert (setup.cues.still & body).sum() / body.sum() < 0.5  # what the old, stillness-only mask would have had
    assert setup.ok and any("the cues disagree" in w for w in setup.warnings)


def test_setup_levels_are_the_bodys_black_and_the_floors_level_of_the_setup_frames() -> None:
    from omnilab.camera.selfmask import setup_levels

    img = _carpet()  # carpet V 125
    v, u = np.mgrid[0 : CAL.image_height, 0 : CAL.image_width]
    body = np.hypot(u - CAL.cx, v - CAL.cy) <= 50
    img[body] = BLACK_BGR  # V 25
    views = np.stack([img, (img * 0.8).astype(np.uint8), img])
    assert setup_levels(views, CAL, body) == (25.0, 125.0)  # the median view's
    assert setup_levels(views, CAL, np.zeros_like(body)) == (0.0, 0.0)


def _sector(cal: Calibration, r0: float, r1: float, a0_deg: float, a1_deg: float) -> np.ndarray:
    """(H, W) bool: the pixels between radii r0 and r1 px from the image centre and image angles a0 to a1 deg."""
    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    r = np.hypot(u - cal.cx, v - cal.cy)
    a = np.degrees(np.arctan2(v - cal.cy, u - cal.cx)) % 360.0
    return (r > r0) & (r <= r1) & (a >= a0_deg) & (a <= a1_deg)


def test_the_body_shape_takes_a_clear_plates_load_and_not_an_obstacle_against_the_body() -> None:
    """A dark camera ring (40 px) on a clear plate that reaches 22 px past it over 120 deg on the left
    (image angles 150-270 deg; by construction the body is ring and plate), on a carpet whose texture
    moves between views. The plate shows the carpet through it, but for a load on or under it: white
    over the whole plate in one view, blue over 150-215 deg in another, grey over 205-270 deg in a
    third (each plate pixel loaded in 2 or 3 of the views, never a majority). Obstacles touch the body,
    each in 2 views: a narrow one on the right (image angles 350-10 deg, out to 200 px; views 1, 3), a
    wide one below (60-100 deg, out to 150 px; views 5, 7). With 8 views: the rays cue (a majority)
    leaves the plate out, the body shape takes it (a quarter of the views, 2 at least, whose body ends at most
    ``plate_px`` past the majority's), the obstacles stay out: their views' bodies go on 110 and 160 px
    past the majority's (the wide one is 2 x 40 sin 20 deg = 27 px wide where it meets the ring, 55 px
    at 80 px: an opening alone would keep it). With the first 4 views the narrow obstacle is a tie (2
    of 4): no majority, and narrow (2 x r sin 10 deg is under 31 px out to 89 px), so the body shape
    opens it away; the plate is still taken."""
    cal = CAL
    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    ring = np.hypot(u - cal.cx, v - cal.cy) <= 40
    plate = _sector(cal, 40, 62, 150, 270)
    body = ring | plate
    narrow = _sector(cal, 40, 200, 350, 360) | _sector(cal, 40, 200, 0, 10)
    wide = _sector(cal, 40, 150, 60, 100)
    loads = {0: (plate, (220, 220, 220)), 1: (_sector(cal, 40, 62, 150, 215), (180, 90, 40)),
             2: (_sector(cal, 40, 62, 205, 270), (120, 120, 120))}
    rng = np.random.default_rng(21)
    views = []
    for k in range(8):
        img = np.clip(_carpet(cal).astype(float) * _blob_gain(cal, rng), 0, 255).astype(np.uint8)
        if k in loads:
            img[loads[k][0]] = loads[k][1]
        if k in (1, 3):
            img[narrow] = BLACK_BGR
        if k in (5, 7):
            img[wide] = BLACK_BGR
        img[ring] = BLACK_BGR
        views.append(img)
    near = cv2.dilate(body.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    far_obstacle = (narrow | wide) & ~near
    off = dataclasses.replace(MaskOptions(), shape_vote=1.0, plate_px=0.0)
    for n in (8, 4):
        cues = mask_cues(views[:n], cal)
        assert (cues.mask & body).sum() >= 0.97 * body.sum(), (n, (cues.mask & body).sum() / body.sum())
        assert (cues.rays & plate).sum() <= 0.2 * plate.sum() and (cues.shape & plate).sum() >= 0.7 * plate.sum()
        assert (cues.mask & far_obstacle).sum() <= 0.01 * far_obstacle.sum(), (n, (cues.mask & far_obstacle).sum())
        assert (cues.mask & ~near).sum() <= 0.01 * body.sum()
        assert any(line.startswith("body shape") for line in cues.report())
        without = mask_cues(views[:n], cal, off)
        assert (without.mask & plate).sum() <= 0.3 * plate.sum() and not without.shape.any()


def test_the_rays_cue_goes_past_a_window_in_the_body_and_not_past_a_strip_of_carpet_to_an_obstacle() -> None:
    """A dark plate of 80 px radius with a window 16 px deep (radii 50-66 px, image angles 20-80 deg,
    about 940 px: more than ``hole_px``) through which the moving carpet shows, 6 views. Along the
    rays through the window the carpet is a floor-coloured run, followed 16 px on (within ``gap_px``
    24) by 14 px that no view shows floor-coloured: the window lies inside the body, which is the
    whole disc (by construction). A window 26 px deep (radii 44-70 px, 200-260 deg) is beyond
    ``gap_px``: the rays stop at it. Boxes 10 px past the plate's edge behind a strip of carpet
    (radii 90-140 px), each in one view at another angle, are no body; without the rule (``gap_px``
    0) the 16 px window is left out."""
    cal = CAL
    v, u = np.mgrid[0 : cal.image_height, 0 : cal.image_width]
    r = np.hypot(u - cal.cx, v - cal.cy)
    plate = r <= 80
    window, deep = _sector(cal, 50, 66, 20, 80), _sector(cal, 44, 70, 200, 260)
    rng = np.random.default_rng(5)
    views = []
    for k in range(6):
        img = np.clip(_carpet(cal).astype(float) * _blob_gain(cal, rng), 0, 255).astype(np.uint8)
        img[plate & ~window & ~deep] = BLACK_BGR
        img[_sector(cal, 90, 140, 100 + 40 * k, 130 + 40 * k)] = BLACK_BGR  # a box behind a strip of carpet
        views.append(img)
    cues = mask_cues(views, cal)
    assert (cues.rays & window).sum() >= 0.97 * window.sum() and (cues.mask & window).sum() >= 0.99 * window.sum()
    assert (cues.rays & deep).sum() <= 0.1 * deep.sum()
    assert (cues.mask & (r > 84)).sum() <= 0.002 * plate.sum()  # no box, no carpet strip
    off = mask_cues(views, cal, dataclasses.replace(MaskOptions(), gap_px=0.0))
    assert (off.rays & window).sum() <= 0.5 * window.sum() and (off.mask & window).sum() <= 0.5 * window.sum()
