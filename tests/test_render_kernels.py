"""The renderer's compiled steps against their plain numpy forms (kept here as the reference):
every pixel's material code the same, bit for bit, on random poses of random layouts, for the
default, a tilted and the realistic camera's calibration and two bin counts; the pixel pass's
floor look-up against cv2.remap; the slab test; the pose check against the even-odd test; and the frame's
lazily computed truth equal to the exact ray cast from its pose."""

import dataclasses

import cv2
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from numba import njit

from omnilab.camera.model import load_calibration
from omnilab.geometry import Pose2, points_in_polygons
from omnilab.sim import render
from omnilab.sim.camera_presets import realistic_calibration
from omnilab.sim.field import exact_ranges, generate_layout
from omnilab.sim.render import (
    BOX_CLASS_BASE,
    M_BACKGROUND,
    M_FLOOR,
    M_OFF_CARPET,
    N_SHADES,
    OmniCamera,
    RenderOptions,
    bin_candidates,
    bin_hits,
    bin_materials,
)

CAL = load_calibration()
CALS = {"default": CAL, "tilted": dataclasses.replace(CAL, tilt_x=0.02, tilt_y=-0.015),
        "realistic": realistic_calibration(CAL)}


def bin_hits_reference(boxes, origin, theta, n_bins):
    """omnilab.sim.render.bin_hits with numpy's lexsort putting the hits into their slots
    (each bin's nearest first)."""
    b, box, t_in, t_out, face = bin_candidates(boxes, origin, theta, n_bins)
    ok = np.isfinite(t_in)
    b, box, t_in, t_out, face = b[ok], box[ok], t_in[ok], t_out[ok], face[ok]
    if b.shape[0] == 0:
        return render._empty_hits(n_bins)
    order = np.lexsort((t_in, b))
    b, box, t_in, t_out, face = b[order], box[order], t_in[order], t_out[order], face[order]
    new_bin = np.concatenate([[True], b[1:] != b[:-1]])
    first = np.maximum.accumulate(np.where(new_bin, np.arange(b.shape[0]), 0))
    rank = np.arange(b.shape[0]) - first
    k = int(rank.max()) + 1
    out_in = np.full((n_bins, k), np.inf)
    out_out = np.full((n_bins, k), np.inf)
    out_box = np.full((n_bins, k), -1, dtype=np.intp)
    out_face = np.zeros((n_bins, k), dtype=np.intp)
    out_in[b, rank] = t_in
    out_out[b, rank] = t_out
    out_box[b, rank] = box
    out_face[b, rank] = face
    return render.BinHits(out_in, out_out, out_box, out_face)


def plain_slope_key(slope):
    return slope / (1.0 + np.abs(slope))


def bin_materials_reference(boxes, hits, shades, focus_height):
    """omnilab.sim.render.bin_materials in numpy, all bins at once: break points (B, J) (:func:`slope_key` of ray slopes, ascending) and the materials
    (B, J + 1) of the runs below, between and above them, along each azimuth bin.

    Seen from the mirror focus at height H, a box of height h entered at ``t_in`` covers the
    slopes ``-H / t_in`` (its foot) to ``(h - H) / t_in`` (its top edge), and, when h < H, up to
    ``(h - H) / t_out`` (its top face). The nearest box covering a slope is seen; where none
    does, the floor below the horizon (slope < 0) and the background above it.
    """
    n_bins, k = hits.t_in.shape
    dummy = 1.5  # key beyond every pixel's (< 1): an empty run at the bin's end
    # Bins that meet no box: floor up to the horizon, background above it.
    bp_all = np.full((n_bins, 3 * k + 1), dummy)
    bp_all[:, 0] = 0.0
    mats_all = np.full((n_bins, 3 * k + 2), M_BACKGROUND, dtype=np.uint8)
    mats_all[:, 0] = M_FLOOR
    rows = np.flatnonzero(hits.box[:, 0] >= 0) if k else np.zeros(0, dtype=np.intp)
    if rows.size == 0:
        return bp_all, mats_all
    t_in, t_out = hits.t_in[rows], hits.t_out[rows]
    hit = hits.box[rows] >= 0
    box = np.where(hit, hits.box[rows], 0)
    n = rows.size
    hmh = boxes.height[box] - focus_height
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = np.where(hit, plain_slope_key(-focus_height / t_in), dummy)
        face_hi = np.where(hit, plain_slope_key(hmh / t_in), dummy)
        hi = np.where(hit, np.where(hmh < 0, plain_slope_key(hmh / t_out), face_hi), dummy)
    bp = np.sort(np.concatenate([lo, face_hi, hi, np.zeros((n, 1))], axis=1), axis=1)
    mid = 0.5 * (np.concatenate([np.full((n, 1), -1.0), bp], axis=1)
                 + np.concatenate([bp, np.full((n, 1), 1.0)], axis=1))  # (n, J + 1)
    mats = np.where(mid < 0, M_FLOOR, M_BACKGROUND).astype(np.intp)
    base = np.asarray(BOX_CLASS_BASE, dtype=np.intp)[boxes.kind[box]]
    side = base + shades[box, hits.face[rows]]
    top = base + N_SHADES
    for j in range(k - 1, -1, -1):  # painter's algorithm over the k depth layers, far to near
        inside = (mid >= lo[:, j, None]) & (mid <= hi[:, j, None])
        code = np.where(mid > face_hi[:, j, None], top[:, j, None], side[:, j, None])
        mats = np.where(inside, code, mats)
    bp_all[rows] = bp
    mats_all[rows] = mats
    return bp_all, mats_all


def reference_codes(cam: OmniCamera, pose: Pose2) -> np.ndarray:
    """Steps 1-4 of omnilab.sim.render's docstring in plain numpy: the break points of every bin
    searched into the sorted pixel keys (``searchsorted``), the runs repeated onto the sorted
    pixels, the floor's texture codes merged by a minimum, and the sorted pixels scattered into
    the image."""
    geo = cam.geometry
    hits = bin_hits(cam.boxes, pose.xy, pose.theta, geo.n_bins)
    bp, mats = bin_materials_reference(cam.boxes, hits, cam._shades, cam.cal.focus_height)
    starts = 4.0 * np.arange(geo.n_bins, dtype=float)[:, None]
    breaks = np.concatenate([starts, starts + 2.0 + bp], axis=1).ravel()
    mats = mats.ravel()
    keep = np.concatenate([[True], mats[1:] != mats[:-1]])  # merge runs of one material
    pos = np.searchsorted(geo.keys, breaks[keep])
    runs = np.diff(np.append(pos, geo.keys.shape[0]))
    sorted_codes = np.repeat(mats[keep], runs)
    tex = cam.texture
    c, s, r = np.cos(pose.theta), np.sin(pose.theta), tex.resolution
    n = geo.flat_index.shape[0]

    def packed(a):  # the sorted pixels' floor points as a (rows, 512) map (cv2.remap's size limit)
        out = np.zeros(-(-n // 512) * 512, dtype=np.float32)
        out[:n] = a.reshape(-1)[geo.flat_index]
        return out.reshape(-1, 512)

    fx, fy = packed(geo.floor_x), packed(geo.floor_y)
    map_x = cv2.addWeighted(fx, c / r, fy, -s / r, (pose.x - tex.x0) / r)
    map_y = cv2.addWeighted(fx, s / r, fy, c / r, (pose.y - tex.y0) / r)
    floor = cv2.remap(tex.codes, map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                      borderValue=M_OFF_CARPET).reshape(-1)[:n]
    codes = geo.base_codes.copy()
    codes.reshape(-1)[geo.flat_index] = np.minimum(sorted_codes, floor)
    return codes


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), x=st.floats(-2.9, 2.9), y=st.floats(-1.9, 1.9), theta=st.floats(-np.pi, np.pi),
       n_bins=st.sampled_from([360, 720, 2048]), focus=st.sampled_from([0.1, 0.2, 0.4, 1.0]))
@example(seed=0, x=2.9, y=0.25, theta=0.0, n_bins=360, focus=0.1)  # on a box's face: break points at -1 and 1
def test_bin_hits_and_materials_equal_the_plain_numpy_forms(seed, x, y, theta, n_bins, focus):
    """Each bin's boxes met (nearest first), break points and run materials, bit for bit (the focus height below, at and
    above the boxes' tops: top faces seen or not)."""
    layout = generate_layout(seed)
    pose = clear_pose(layout, x, y, theta)
    if pose is None:
        return
    cam = OmniCamera(CAL, layout, n_bins=n_bins)
    hits = bin_hits(cam.boxes, pose.xy, pose.theta, n_bins)
    ref = bin_hits_reference(cam.boxes, pose.xy, pose.theta, n_bins)
    for name in ("t_in", "t_out", "box", "face"):
        a, b = getattr(hits, name), getattr(ref, name)
        assert a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b), name
    got = bin_materials(cam.boxes, hits, cam._shades, focus)
    want = bin_materials_reference(cam.boxes, hits, cam._shades, focus)
    assert got[0].shape == want[0].shape and got[1].shape == want[1].shape
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def clear_pose(layout, x, y, theta):
    pose = Pose2(x, y, theta)
    return None if points_in_polygons(pose.xy[None], layout.corners())[0].any() else pose


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), cal=st.sampled_from(sorted(CALS)), n_bins=st.sampled_from([720, 2048]),
       x=st.floats(-2.9, 2.9), y=st.floats(-1.9, 1.9), theta=st.floats(-np.pi, np.pi))
def test_material_codes_equal_the_plain_numpy_form(seed, cal, n_bins, x, y, theta):
    layout = generate_layout(seed)
    pose = clear_pose(layout, x, y, theta)
    if pose is None:
        return
    cam = OmniCamera(CALS[cal], layout, n_bins=n_bins)
    got = cam.material_codes(pose)
    want = reference_codes(cam, pose)
    assert np.array_equal(got, want), f"{int((got != want).sum())} pixels differ"


def test_material_codes_equal_the_plain_numpy_form_on_a_drive():
    """Frame after frame along a straight drive past the boxes (poses close to boxes included)."""
    layout = generate_layout(5)
    cam = OmniCamera(CAL, layout)
    n = 0
    for x in np.linspace(-2.8, 2.8, 40):
        pose = clear_pose(layout, x, 0.1 * np.sin(3 * x), 0.4 * x)
        if pose is not None:
            n += 1
            assert np.array_equal(cam.material_codes(pose), reference_codes(cam, pose))
    assert n >= 30


def test_the_truth_is_the_exact_ray_cast_from_the_frames_pose():
    layout = generate_layout(2)
    cam = OmniCamera(CAL, layout, RenderOptions(seed=1), n_lines=90, max_range=3.5)
    pose = Pose2(-1.9, 0.2, 0.3)
    frame = cam.render(pose, 0.0)
    cam.render(Pose2(1.0, -0.5, 2.0), 0.1)  # a later frame does not change this one's truth
    ranges, boundary = exact_ranges(layout, pose, cam.angles, 3.5)
    assert np.array_equal(frame.true_ranges, ranges)
    assert np.array_equal(frame.true_boundary, boundary)
    assert frame.true_ranges is frame.true_ranges  # computed once
    assert np.isfinite(ranges).any() and np.isfinite(boundary).any()


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_pixel_pass_looks_the_floor_up_as_cv2_remap_does(seed):
    """The nearest texel, ties to even, off the carpet beyond the texture: cv2.remap's nearest look-up, on maps full
    of half-way points, points just beside them and points beyond the texture (every bin floor up to the horizon);
    the same from the whole texture and from the part the camera reads (its texels not off the carpet), with and
    without the realistic camera's clutter beyond the carpet."""
    rng = np.random.default_rng(seed)
    cam = OmniCamera(CAL, generate_layout(0), RenderOptions(surroundings=bool(seed % 2), seed=seed % 7))
    geo, tex = cam.geometry, cam.texture.codes
    h, w = tex.shape
    n = geo.packed_floor_x.size
    mx, my = rng.uniform(-3, w + 3, n), rng.uniform(-3, h + 3, n)
    for m in (mx, my):
        pick = rng.random(n)
        m[pick < 0.4] = np.floor(m[pick < 0.4]) + 0.5
        m[pick > 0.9] = np.floor(m[pick > 0.9]) + 0.5 + rng.choice([-1e-4, 1e-4], int((pick > 0.9).sum()))
    mx, my = mx.astype(np.float32).reshape(-1, 512), my.astype(np.float32).reshape(-1, 512)
    bp = np.zeros((geo.n_bins, 1))
    mats = np.tile(np.array([M_FLOOR, M_BACKGROUND], dtype=np.uint8), (geo.n_bins, 1))
    want = cv2.remap(tex, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=M_OFF_CARPET)
    part, row0, col0 = cam.texture.lookup
    assert part.size < tex.size and (part != M_OFF_CARPET).sum() == (tex != M_OFF_CARPET).sum()
    identity = np.array([1, 0, 0, 0, 1, 0], dtype=np.float32)  # the maps as the floor points: fma(x, 1, fma(y, 0, 0))
    for lookup in ((tex, 0, 0), (part, row0, col0)):
        codes = np.zeros(CAL.image_width * CAL.image_height, dtype=np.uint8)
        render.fill_codes(geo.spans, geo.keys, geo.flat_index, geo.bin_start, bp, mats, mx.reshape(-1), my.reshape(-1),
                          identity, *lookup, render.IDENTITY_LUT, codes)
        assert np.array_equal(codes[geo.raster_index[:geo.n_floor]], want.reshape(-1)[:geo.n_floor])
        assert (codes[geo.raster_index[geo.n_floor:]] == M_BACKGROUND).all()
        outside = np.ones(codes.shape, dtype=bool)
        outside[geo.raster_index] = False
        assert np.array_equal(codes[outside], geo.base_codes.reshape(-1)[outside])


@njit
def _fused_maps(fx, fy, coef):
    out = np.empty((2, fx.shape[0]), dtype=np.float32)
    for i in range(fx.shape[0]):
        out[0, i] = render.fma32(fx[i], coef[0], render.fma32(fy[i], coef[1], coef[2]))
        out[1, i] = render.fma32(fx[i], coef[3], render.fma32(fy[i], coef[4], coef[5]))
    return out


# OpenCV's addWeighted fuses its multiply-adds in its AVX2 code, dispatched on a CPU with AVX2 and FMA3
# (cvdef.h's CV_CPU_AVX2 = 11, CV_CPU_FMA3 = 12); elsewhere it rounds twice and this equality cannot hold
CV2_FUSES = cv2.checkHardwareSupport(11) and cv2.checkHardwareSupport(12)


@pytest.mark.skipif(not CV2_FUSES, reason="this CPU lacks AVX2 or FMA3: OpenCV's addWeighted does not fuse")
@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), cal=st.sampled_from(sorted(CALS)), x=st.floats(-3.0, 3.0),
       y=st.floats(-2.0, 2.0), theta=st.floats(-np.pi, np.pi))
def test_the_pixel_pass_computes_the_floor_maps_as_cv2_addweighted_does(seed, cal, x, y, theta):
    """The fused multiply-adds the pixel pass forms its texture coordinates with are cv2.addWeighted's on float32
    images, bit for bit, on every packed floor point of the camera (and random points)."""
    cam = OmniCamera(CALS[cal], generate_layout(seed % 50))
    pose = Pose2(x, y, theta)
    geo = cam.geometry
    want_x, want_y = cam.floor_maps(pose)
    got = _fused_maps(geo.packed_floor_x.reshape(-1), geo.packed_floor_y.reshape(-1), cam.map_coefficients(pose))
    assert np.array_equal(got[0], want_x.reshape(-1)) and np.array_equal(got[1], want_y.reshape(-1))
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-6, 6, (2, 512 * 64)).astype(np.float32)
    k = cam.map_coefficients(pose).astype(float)
    want = [cv2.addWeighted(pts[0].reshape(-1, 512), k[i], pts[1].reshape(-1, 512), k[i + 1], k[i + 2]).reshape(-1)
            for i in (0, 3)]
    got = _fused_maps(pts[0], pts[1], cam.map_coefficients(pose))
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


@pytest.mark.parametrize("surroundings", [False, True])
def test_far_floor_is_drawn_off_the_carpet_without_a_look_up_exactly_where_the_look_up_gives_that(surroundings):
    """The pixels whose floor point lies beyond the camera's far distance (a good share of the floor) show floor off
    the carpet from every pose on the carpet: the frame drawn with them as off-carpet runs equals the one that looks
    every floor pixel up, from the carpet's corners and edges facing every way (the farthest the texture can be)."""
    layout = generate_layout(3)
    cam = OmniCamera(CAL, layout, RenderOptions(surroundings=surroundings, seed=1))
    geo = cam.geometry
    far = cam._spans[:, 2] == M_OFF_CARPET
    assert cam._spans[far, 1].sum() > 0.1 * geo.n_floor
    hl, hw = layout.field.carpet_length / 2, layout.field.carpet_width / 2
    for x, y in ((-hl, -hw), (hl, hw), (hl, -hw), (-hl, hw), (0.0, hw), (hl, 0.0)):
        for theta in np.linspace(-np.pi, np.pi, 8, endpoint=False):
            pose = Pose2(x, y, theta)
            got = cam.material_codes(pose)
            out = np.empty(got.size, dtype=np.uint8)
            hits = bin_hits(cam.boxes, pose.xy, pose.theta, geo.n_bins, cam._corners)
            bp, mats = bin_materials(cam.boxes, hits, cam._shades, cam.cal.focus_height)
            render.fill_codes(geo.spans, geo.keys, geo.flat_index, geo.bin_start, bp, mats, geo.packed_floor_x.reshape(-1),
                              geo.packed_floor_y.reshape(-1), cam.map_coefficients(pose), *cam.texture.lookup,
                              render.IDENTITY_LUT, out)
            assert np.array_equal(got.reshape(-1), out)


def test_the_spans_cut_each_row_into_runs_of_one_kind():
    """Every pixel in exactly one span, the spans in image order and within one row each, a span's code the kind of
    each of its pixels (the floor below the horizon, the background above it, the rim and body outside the annulus),
    and a floor span's packed position the count of floor pixels before it (the packed maps' order)."""
    for cal in CALS.values():
        geo = render.camera_geometry(cal)
        h, w = cal.shape
        start, length, code, pos = geo.spans.T
        assert start[0] == 0 and np.array_equal(start[1:], (start + length)[:-1]) and start[-1] + length[-1] == h * w
        assert ((start // w) == ((start + length - 1) // w)).all()
        kind = geo.base_codes.reshape(-1).copy()
        kind[geo.raster_index[:geo.n_floor]] = M_FLOOR
        kind[geo.raster_index[geo.n_floor:]] = M_BACKGROUND
        assert np.array_equal(np.repeat(code, length), kind)
        floor = code == M_FLOOR
        assert np.array_equal(pos[floor], np.concatenate([[0], np.cumsum(length[floor])[:-1]]))
        assert np.array_equal(np.concatenate([np.arange(s, s + n) for s, n in zip(start[floor], length[floor])]),
                              geo.raster_index[:geo.n_floor])


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), cal=st.sampled_from(sorted(CALS)), x=st.floats(-2.9, 2.9),
       y=st.floats(-1.9, 1.9), theta=st.floats(-np.pi, np.pi))
def test_the_clean_frame_is_the_colour_and_label_of_each_material_code(seed, cal, x, y, theta):
    """The clean camera's image, drawn by the pixel pass in colour, is the colour table of the material codes, and its
    label image (computed when first read) their label table, bit for bit."""
    layout = generate_layout(seed)
    pose = clear_pose(layout, x, y, theta)
    if pose is None:
        return
    cam = OmniCamera(CALS[cal], layout, RenderOptions(seed=0))
    frame = cam.render(pose)
    codes = cam.material_codes(pose)
    assert np.array_equal(frame.image, cv2.applyColorMap(codes, cam._colour_lut))
    assert np.array_equal(frame.labels, cv2.LUT(codes, cam._label_lut)) and frame.labels is frame.labels


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), box=st.integers(0, 7),
       u=st.one_of(st.sampled_from([-1.0, -1.0 - 1e-12, 0.0, 1.0, 1.0 + 1e-12, 1.0 - 1e-12]), st.floats(-1.3, 1.3)),
       v=st.one_of(st.sampled_from([-1.0, 0.0, 1.0, 1.0 + 1e-12]), st.floats(-1.3, 1.3)))
def test_a_pose_is_refused_exactly_when_it_lies_inside_a_footprint(seed, box, u, v):
    """The pose check (bounding boxes first) against the even-odd test on every footprint, on and around a box's
    edges and corners."""
    layout = generate_layout(seed)
    corners = layout.corners()
    c = corners[box % layout.n]
    p = c[0] + (1 + u) / 2 * (c[1] - c[0]) + (1 + v) / 2 * (c[3] - c[0])
    pose = Pose2(float(p[0]), float(p[1]), 0.0)
    cam = OmniCamera(CAL, layout)
    if points_in_polygons(p[None], corners)[0].any():
        with pytest.raises(ValueError, match="inside an obstacle"):
            cam.check_pose(pose)
    else:
        cam.check_pose(pose)


def slab_reference(boxes, origin, angle, box):
    """omnilab.sim.render._slab in numpy: the slab test of each ray against its box."""
    rel = origin[None, :] - boxes.centers[box]
    yaw = boxes.yaw[box]
    cy, sy = np.cos(yaw), np.sin(yaw)
    ox = cy * rel[:, 0] + sy * rel[:, 1]
    oy = -sy * rel[:, 0] + cy * rel[:, 1]
    dx, dy = np.cos(angle - yaw), np.sin(angle - yaw)
    hx, hy = boxes.half[box, 0], boxes.half[box, 1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv_x, inv_y = 1.0 / dx, 1.0 / dy
        ax, bx = (-hx - ox) * inv_x, (hx - ox) * inv_x
        ay, by = (-hy - oy) * inv_y, (hy - oy) * inv_y
    txmin, tymin = np.fmin(ax, bx), np.fmin(ay, by)
    t_in = np.fmax(txmin, tymin)
    t_out = np.fmin(np.fmax(ax, bx), np.fmax(ay, by))
    hit = (t_in <= t_out) & (t_in > 0.0)
    face = np.where(txmin >= tymin, (dx < 0).astype(np.intp), 2 + (dy < 0))
    return np.where(hit, t_in, np.inf), np.where(hit, t_out, np.inf), face


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), x=st.floats(-2.9, 2.9), y=st.floats(-1.9, 1.9),
       theta=st.one_of(st.sampled_from([0.0, np.pi / 2, -np.pi, np.pi / 4]), st.floats(-np.pi, np.pi)),
       on_edge=st.booleans())
def test_the_slab_test_equals_the_plain_numpy_form(seed, x, y, theta, on_edge):
    """Every ray against every box (the goals' walls are axis-aligned: rays along their slabs included, from the
    origin on a wall's plane too), entry, exit and face bit for bit."""
    boxes = render.scene_boxes(generate_layout(seed))
    if on_edge:  # on the plane of the last goal wall's +y face
        x, y = boxes.centers[-1, 0] + 0.3, boxes.centers[-1, 1] + boxes.half[-1, 1]
    origin = np.array([x, y])
    angle = np.repeat(theta + np.arange(16) * (np.pi / 8), boxes.centers.shape[0])
    box = np.tile(np.arange(boxes.centers.shape[0]), 16)
    got, want = render._slab(boxes, origin, angle, box), slab_reference(boxes, origin, angle, box)
    for a, b in zip(got, want):
        assert a.dtype == b.dtype and np.array_equal(a, b)
