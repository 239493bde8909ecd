"""The renderer's compiled steps against their plain numpy forms (kept here as the reference):
every pixel's material code the same, bit for bit, on random poses of random layouts, for the
default, a tilted and the realistic camera's calibration and two bin counts; and the frame's
lazily computed truth equal to the exact ray cast from its pose."""

import dataclasses

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from omnilab.camera.model import load_calibration
from omnilab.geometry import Pose2, points_in_polygons
from omnilab.sim.camera_presets import realistic_calibration
from omnilab.sim.field import exact_ranges, generate_layout
from omnilab.sim.render import M_OFF_CARPET, OmniCamera, RenderOptions, bin_hits, bin_materials

CAL = load_calibration()
CALS = {"default": CAL, "tilted": dataclasses.replace(CAL, tilt_x=0.02, tilt_y=-0.015),
        "realistic": realistic_calibration(CAL)}


def reference_codes(cam: OmniCamera, pose: Pose2) -> np.ndarray:
    """Steps 1-4 of omnilab.sim.render's docstring in plain numpy: the break points of every bin
    searched into the sorted pixel keys (``searchsorted``), the runs repeated onto the sorted
    pixels, the floor's texture codes merged by a minimum, and the sorted pixels scattered into
    the image."""
    geo = cam.geometry
    hits = bin_hits(cam.boxes, pose.xy, pose.theta, geo.n_bins)
    bp, mats = bin_materials(cam.boxes, hits, cam._shades, cam.cal.focus_height)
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
