"""The synthetic omnidirectional camera: what the robot's hyperbolic-mirror camera would see.

Given a :class:`~omnilab.sim.field.Layout`, the robot's pose and a
:class:`~omnilab.camera.model.Calibration`, :class:`OmniCamera` renders the 659 x 493 BGR image
of the HyperOmni Vision camera (Yamazawa et al.): the green carpet with its white markings and
red boundary lines, the black obstacles as 3-D boxes (ray-cast, so they show as the radial
shapes of a real omnidirectional image, their tops reaching above the horizon because the boxes
are taller than the mirror focus), the blue and yellow goals, the robot body inside the inner
radius, the walls (background) above the horizon and the dark area outside the mirror rim.
Beside each image it returns the ground truth: a per-pixel :class:`Label` image and the true
floor distances to the nearest obstacle and boundary line along each scan line
(:func:`omnilab.sim.field.exact_ranges` at the mirror axis = robot centre).

How it is fast (one core, well under the camera's 11.1 ms per frame; the per-bin and per-pixel
steps are compiled with numba, held bit for bit to their numpy forms by tests/test_render_kernels.py). The viewing ray of every
pixel is fixed in the robot frame for a calibration (``cal.pixel_to_ray``, tilt included), so it
is computed once: each annulus pixel gets its robot-frame azimuth bin and its slope (vertical
over horizontal part of the ray), and the pixels are sorted by (bin, slope). Per frame:

1. a 2-D slab test of each box footprint against the azimuth bins it subtends gives, per bin,
   the boxes met, nearest first, with their entry and exit distances ``t_in``, ``t_out`` (m);
2. seen from the mirror focus at height H, a box of height h covers the ray slopes
   ``-H / t_in`` (its foot) to ``(h - H) / t_in`` (its top edge), and, when h < H (the goals),
   its top face up to ``(h - H) / t_out``; the nearest box covering a slope is seen, elsewhere
   the floor (slope < 0) or the background (above the horizon). This gives per bin a few slope
   break points and the material of the runs between them;
3. one compiled pass (:func:`fill_colours`, numba) draws the image run by run along its rows
   (:attr:`CameraGeometry.spans`): below the horizon the floor, whose pixels look their world
   floor point up in a top-down field texture (1 cm/texel, drawn once from
   ``FieldSpec.markings()`` in ``PALETTE``'s colours; the nearest texel, as ``cv2.remap`` would
   give; only the part of the texture that is not plain floor off the carpet is read, which
   stays in the cache), above it the background, outside the annulus the rim and the body;
4. then, bin by bin over the pixels sorted by (bin, slope), only the runs a box covers are
   drawn over it: each run's end among its bin's pixels is found by bisection, as a
   ``searchsorted`` of the break points into the sorted keys gives (no per-pixel work per box,
   none at all in a bin that meets no box);
5. look-up tables turn material codes into BGR colours (faces shaded by their world normal) as
   they are drawn, and into :class:`Label` values (the clean camera's label image is drawn when
   ``Frame.labels`` is first read: a closed loop reads only the image); uneven lighting, blur
   and sensor noise (all seeded) come last.

Pixels take the azimuth of their bin's centre, so silhouette edges are exact to half a bin
(``pi / n_bins`` rad: 1.5 mrad, 0.35 px at the rim for the default 2048 bins); every other pixel
is exact for its centre ray (no anti-aliasing).

A real camera (the options of :class:`RenderOptions` beyond noise, blur and lighting, all off by
default; :mod:`omnilab.sim.camera_presets` turns them on together). Fixed to the robot, drawn
once per camera from ``seed``: an irregular robot body off the mirror axis (two-tone, with dark
parts), the mirror's support rod (a radial band to the rim) and straight struts across the
image, labelled ``BODY`` and ``MOUNT`` so that a test can compare a self-mask with the truth.
Fixed to the world: a mottled carpet and soft shadows under the boxes (a gain texture on the
floor, looked up with the floor's own map), dark clutter on the floor beyond the carpet's long
sides (``CLUTTER``), textured walls above the horizon (panels and a dark skirting band by world
azimuth). On the lens: vignetting, a colour tint, an exposure that follows the scene's mean
brightness, motion blur from the robot's own motion (the world rendered at ``motion_samples``
poses along the exposure, which ends at the frame's time, and averaged; the robot's own parts
stay sharp; the velocity is the one given to :meth:`OmniCamera.render`, else the difference of
the last two rendered poses; ``Frame.exposure_pose`` is the pose at the exposure's middle, where
the image's content is centred),
specular highlights on the black boxes' lit faces and tops, and JPEG compression last.
"""

from __future__ import annotations

import enum
import functools
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
from numpy.typing import NDArray

from omnilab.camera.model import Calibration, load_calibration
from omnilab.geometry import Pose2, box_corners, points_in_polygons
from omnilab.params import Params, ParamsError, check_nonnegative, check_positive, check_range
from omnilab.scan import line_angles
from omnilab.sim.field import PALETTE, FieldSpec, Layout, Palette, exact_ranges


class Label(enum.IntEnum):
    """What a pixel of a rendered image shows (the ground-truth label image's values)."""

    OUTSIDE = 0  # outside the mirror rim
    FLOOR = 1  # carpet or floor beyond it
    WHITE_LINE = 2  # white field marking
    BOUNDARY = 3  # red boundary line
    OBSTACLE = 4  # black box
    GOAL_BLUE = 5
    GOAL_YELLOW = 6
    BODY = 7  # the robot's own body inside the inner radius
    BACKGROUND = 8  # above the horizon, nothing hit (walls)
    MARKER = 9  # calibration marker disc on the floor
    MOUNT = 10  # the mirror's support rod and struts (robot-fixed)
    CLUTTER = 11  # dark clutter on the floor beyond the carpet


MARKER_RGB = (220, 40, 220)  # magenta calibration discs
RIM_RGB = (8, 8, 8)  # dark area outside the mirror rim
LIGHT_DIRECTION = 2.2  # rad, world direction the light comes from (for face shading)

# Material codes (uint8) of the per-pixel code image; two tables map them to colour and label.
# Floor materials sit above every other code and M_FLOOR (a floor pixel not yet looked up in the
# texture) above them, so one minimum merges the texture look-up into the codes.
M_RIM, M_BODY, M_BACKGROUND, M_MARKER = 0, 1, 2, 8
M_BODY_DARK, M_MOUNT = 3, 4  # robot-fixed: dark body parts, rod and struts
M_CARPET, M_WHITE, M_RED, M_OFF_CARPET, M_CLUTTER, M_FLOOR = 240, 241, 242, 243, 244, 255
BODY_DARK_RGB = (28, 28, 32)  # black chassis parts of the realistic body
MOUNT_RGB = (22, 22, 24)  # the mirror's rod and struts
CLUTTER_RGB = (30, 28, 34)  # bags, chair legs, cables beyond the carpet
N_SHADES = 8  # shade levels of vertical box faces; code base + N_SHADES is the top face
M_OBSTACLE, M_GOAL_BLUE, M_GOAL_YELLOW = 16, 32, 48  # bases of the box materials
BOX_CLASS_BASE = (M_OBSTACLE, M_GOAL_BLUE, M_GOAL_YELLOW)


@dataclass(frozen=True)
class RenderOptions(Params):
    """Image degradations of the synthetic camera, all reproducible from ``seed``."""

    noise_std: float = 0.0  # grey levels, std of additive Gaussian sensor noise per channel
    blur_sigma: float = 0.0  # px, std of the Gaussian blur (optics, focus)
    lighting: float = 0.0  # relative amplitude of uneven lighting (gain 1 +- lighting), 0..0.8
    seed: int | None = None  # seed of the lighting field and the noise; None = fresh entropy
    camera_seed: int | None = None  # seed of the camera-fixed items (body, mount, tint); None = from seed
    body_radius_px: float = 0.0  # px, mean radius of an irregular robot body; 0 = the round inner disc
    body_irregularity: float = 0.0  # 0-0.5, relative wobble of the body's outline
    body_offset_px: float = 0.0  # px, body centre off the mirror axis (seeded direction)
    rod_width_px: float = 0.0  # px, the mirror's support rod (radial band to the rim); 0 = none
    struts: int = 0  # count of straight struts across the image
    strut_width_px: float = 3.0  # px, their width
    vignetting: float = 0.0  # 0-0.9, share of brightness lost at the mirror rim (quadratic falloff)
    tint: float = 0.0  # 0-0.5, amplitude of the seeded per-channel colour gain (white balance)
    auto_exposure: float = 0.0  # 0-1, how far the exposure follows the scene (1: mean brightness held)
    exposure_target: float = 110.0  # grey level, the mean brightness auto exposure aims at
    motion_blur: float = 0.0  # s, exposure time over which the robot's own motion smears the world
    motion_samples: int = 4  # sub-frames rendered along the exposure (motion_blur > 0)
    specular: float = 0.0  # 0-1, highlight on the black boxes' lit faces and tops
    shadow: float = 0.0  # 0-0.8, darkening of the floor under the boxes' edges
    shadow_radius: float = 0.12  # m, reach of the soft shadow around a box
    carpet_texture: float = 0.0  # 0-0.3, relative std of the carpet's world-fixed mottling
    surroundings: bool = False  # textured walls above the horizon, dark clutter beyond the carpet
    jpeg_quality: int = 0  # 1-100, JPEG compression quality; 0 = none

    def __post_init__(self) -> None:
        check_nonnegative("noise_std", self.noise_std)
        check_nonnegative("blur_sigma", self.blur_sigma)
        check_range("lighting", self.lighting, 0.0, 0.8)
        for name in ("body_radius_px", "body_offset_px", "rod_width_px", "motion_blur", "shadow_radius"):
            check_nonnegative(name, getattr(self, name))
        check_positive("strut_width_px", self.strut_width_px)
        check_range("body_irregularity", self.body_irregularity, 0.0, 0.5)
        check_range("vignetting", self.vignetting, 0.0, 0.9)
        check_range("tint", self.tint, 0.0, 0.5)
        check_range("auto_exposure", self.auto_exposure, 0.0, 1.0)
        check_range("exposure_target", self.exposure_target, 1.0, 254.0)
        check_range("specular", self.specular, 0.0, 1.0)
        check_range("shadow", self.shadow, 0.0, 0.8)
        check_range("carpet_texture", self.carpet_texture, 0.0, 0.3)
        for name, lo, hi in (("struts", 0, 8), ("motion_samples", 1, 16), ("jpeg_quality", 0, 100)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ParamsError(f"{name} must be an integer in [{lo}, {hi}], got {v!r}")
        if self.camera_seed is not None and (isinstance(self.camera_seed, bool) or not isinstance(self.camera_seed, int)
                                             or self.camera_seed < 0):
            raise ParamsError(f"camera_seed must be None or a non-negative integer, got {self.camera_seed!r}")
        if not isinstance(self.surroundings, bool):
            raise ParamsError(f"surroundings must be true or false, got {self.surroundings!r}")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int)
                                      or self.seed < 0):
            raise ParamsError(f"seed must be None or a non-negative integer, got {self.seed!r}")


@dataclass(frozen=True, eq=False)
class Frame:
    """One rendered camera frame and its ground truth.

    ``label_image`` and ``truth`` give the truth itself or a function of no arguments that
    computes it, called the first time it is read (a closed loop reads only the image: the label
    image of the clean camera and the exact ray cast behind the true ranges are skipped)."""

    image: NDArray[np.uint8]  # (H, W, 3) BGR
    label_image: NDArray[np.uint8] | Callable[[], NDArray[np.uint8]] = field(repr=False)  # (H, W) Label values (before noise: the truth), or a function giving them
    pose: Pose2  # world pose of the robot (mirror axis = robot centre)
    truth: tuple[NDArray[np.float64], NDArray[np.float64]] | Callable[[], tuple[NDArray[np.float64], NDArray[np.float64]]] = field(repr=False)  # (true_ranges, true_boundary) or a function giving them
    angles: NDArray[np.float64]  # (N,) rad, robot frame, = scan.line_angles(N)
    time: float = 0.0  # s, the end of the exposure
    exposure_pose: Pose2 | None = None  # world pose at the middle of a motion-blurred exposure, where the image's content is centred; None: sharp (= pose)

    @functools.cached_property
    def labels(self) -> NDArray[np.uint8]:
        """(H, W) :class:`Label` values of the pixels (before noise: the truth)."""
        return self.label_image() if callable(self.label_image) else self.label_image

    @functools.cached_property
    def _truth(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.truth() if callable(self.truth) else self.truth

    @property
    def true_ranges(self) -> NDArray[np.float64]:
        """(N,) m, floor distance to the nearest obstacle along each scan line; inf = none."""
        return self._truth[0]

    @property
    def true_boundary(self) -> NDArray[np.float64]:
        """(N,) m, distance to the nearest red boundary line along each scan line; inf = none."""
        return self._truth[1]

    @property
    def seen_pose(self) -> Pose2:
        """The pose the image shows the world from: a motion-blurred frame averages the world over
        its exposure, which ends at ``time``, so its content is centred half the exposure earlier
        (``exposure_pose``); a sharp frame's is ``pose``. ``true_ranges`` are from ``pose``."""
        return self.pose if self.exposure_pose is None else self.exposure_pose


# -- static per-calibration geometry -----------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CameraGeometry:
    """Viewing rays of one calibration, precomputed once (all arrays read-only).

    ``keys`` are the annulus pixels' sort keys ``4 * bin + slope_key + 2`` in ascending order,
    ``flat_index`` their flat indices into the (H, W) image in that same order and
    ``bin_start`` where each azimuth bin's pixels start among them. ``raster_index`` holds the
    same pixels in image order, the ``n_floor`` pixels below the horizon (key below ``4 * bin +
    2``) first, then the others; the packed floor maps hold their floor points in that order
    (only the first ``floor_rows`` rows can show the floor). ``spans`` cut every image row into
    runs of one kind, in image order, each (first flat index q0, length n, code, p0): ``M_FLOOR``
    for pixels below the horizon, whose floor points are the packed ones at p0 .. p0 + n - 1;
    else the code every pixel of the run shows unless a box covers it (``M_BACKGROUND`` above the
    horizon, the rim's and the body's codes outside the annulus).
    """

    n_bins: int
    keys: NDArray[np.float64]  # (P,) sorted pixel keys
    flat_index: NDArray[np.int32]  # (P,) flat image index of each sorted key (int32: less for the box pass to read)
    bin_start: NDArray[np.intp]  # (n_bins + 1,) first sorted position of each bin's pixels (and P)
    floor_x: NDArray[np.float32]  # (H, W) m, robot-frame floor point of each pixel's ray (0 if none)
    floor_y: NDArray[np.float32]  # (H, W) m
    raster_index: NDArray[np.int32]  # (P,) the annulus pixels' flat indices, below the horizon first, each part ascending
    spans: NDArray[np.int32]  # (S, 4) runs of each image row: first flat index, length, code, first packed position
    n_floor: int  # the pixels below the horizon (first in raster_index)
    floor_rows: int  # rows of the packed maps that hold them
    packed_floor_x: NDArray[np.float32]  # (rows, 512) floor_x of the pixels in raster_index's order, zero-padded
    packed_floor_y: NDArray[np.float32]  # (rows, 512) (a 2-D map for cv2.remap)
    base_codes: NDArray[np.uint8]  # (H, W) rim / body codes, annulus to be filled per frame
    radius: NDArray[np.float32]  # (H, W) px from the image centre


def image_spans(kind: NDArray[np.uint8], floor: NDArray[np.bool_] | None = None) -> NDArray[np.int32]:
    """(S, 4) the runs of equal ``kind`` (H, W) along each row, in image order: first flat index,
    length, kind, and the count of ``floor`` pixels (default: ``kind == M_FLOOR``) before the
    run (its first position among the floor pixels in image order)."""
    h, w = kind.shape
    flat = kind.reshape(-1)
    floor = flat == M_FLOOR if floor is None else floor.reshape(-1)
    new = np.ones(flat.shape[0], dtype=bool)
    new[1:] = flat[1:] != flat[:-1]
    new[::w] = True  # a run ends with its row
    start = np.flatnonzero(new)
    length = np.diff(np.append(start, flat.shape[0]))
    floor_before = np.concatenate([[0], np.cumsum(floor)])[start]
    return np.column_stack([start, length, flat[start], floor_before]).astype(np.int32)


@functools.lru_cache(maxsize=8)
def near_floor_spans(geo: CameraGeometry, far: float) -> NDArray[np.int32]:
    """``geo.spans`` with the floor pixels whose floor point lies more than ``far`` m from the
    mirror axis as runs of ``M_OFF_CARPET`` (floor off the carpet, drawn without a texture
    look-up), the others' packed positions unchanged (cached per geometry and distance)."""
    h, w = geo.base_codes.shape
    kind = np.repeat(geo.spans[:, 2], geo.spans[:, 1]).astype(np.uint8)
    floor = kind == M_FLOOR
    n = geo.n_floor
    dist = np.hypot(geo.packed_floor_x.reshape(-1)[:n].astype(float), geo.packed_floor_y.reshape(-1)[:n].astype(float))
    kind[geo.raster_index[:n][dist > far]] = M_OFF_CARPET
    spans = image_spans(kind.reshape(h, w), floor)
    spans.setflags(write=False)
    return spans


@functools.lru_cache(maxsize=4)
def camera_geometry(cal: Calibration, n_bins: int = 2048) -> CameraGeometry:
    """Static ray geometry of ``cal`` with ``n_bins`` azimuth bins (cached per calibration)."""
    h, w = cal.shape
    v, u = np.mgrid[0:h, 0:w]
    radius = np.hypot(u - cal.cx, v - cal.cy)
    ray = cal.pixel_to_ray(np.column_stack([u.ravel(), v.ravel()]).astype(float))  # (HW, 3)
    horiz = np.hypot(ray[:, 0], ray[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(horiz > 0, ray[:, 2] / horiz, np.sign(ray[:, 2]) * np.inf)
    key = np.where(np.isfinite(slope), slope_key(slope), np.sign(slope))
    azimuth = np.arctan2(ray[:, 1], ray[:, 0])
    # Floor point of every downward ray (robot frame), clipped to 1 km along its direction.
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(ray[:, 2] < 0, cal.focus_height / -ray[:, 2], 0.0)
    dist = np.minimum(t * horiz, 1000.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(horiz > 0, dist / horiz, 0.0)
    floor_x = (ray[:, 0] * scale).reshape(h, w).astype(np.float32)
    floor_y = (ray[:, 1] * scale).reshape(h, w).astype(np.float32)
    annulus = ((radius >= cal.inner_radius_px) & (radius <= cal.outer_radius_px)).ravel()
    idx = np.flatnonzero(annulus)
    bins = np.rint(azimuth[idx] * (n_bins / (2 * np.pi))).astype(np.int64) % n_bins
    keys = 4.0 * bins + key[idx] + 2.0
    order = np.argsort(keys, kind="stable")
    base = np.full((h, w), M_RIM, dtype=np.uint8)
    base[radius < cal.inner_radius_px] = M_BODY
    flat_index = idx[order].astype(np.int32)
    rows = -(-flat_index.shape[0] // 512)
    below = keys < 4.0 * bins + 2.0  # the floor can be seen (the pixel pass's horizon break)
    walk = np.concatenate([np.flatnonzero(below), np.flatnonzero(~below)])
    n_floor = int(below.sum())

    def packed(a: NDArray[np.float32]) -> NDArray[np.float32]:
        out = np.zeros(rows * 512, dtype=np.float32)
        out[: idx.shape[0]] = a.reshape(-1)[idx[walk]]
        return out.reshape(rows, 512)

    kind = base.copy().reshape(-1)
    kind[idx] = np.where(below, M_FLOOR, M_BACKGROUND)
    bin_start = np.searchsorted(keys[order], 4.0 * np.arange(n_bins + 1)).astype(np.intp)
    geo = CameraGeometry(n_bins, keys[order], flat_index, bin_start, floor_x, floor_y, idx[walk].astype(np.int32),
                         image_spans(kind.reshape(h, w)), n_floor, -(-n_floor // 512), packed(floor_x), packed(floor_y),
                         base, radius.astype(np.float32))
    for a in (geo.keys, geo.flat_index, geo.bin_start, geo.floor_x, geo.floor_y, geo.raster_index, geo.spans,
              geo.packed_floor_x, geo.packed_floor_y, geo.base_codes, geo.radius):
        a.setflags(write=False)
    return geo


# -- scene: boxes and floor texture -----------------------------------------------------------
@dataclass(frozen=True, eq=False)
class BoxSet:
    """Upright boxes of the scene: obstacles then goal parts (world frame, m)."""

    centers: NDArray[np.float64]  # (M, 2)
    half: NDArray[np.float64]  # (M, 2) half sizes along the box's own x, y
    yaw: NDArray[np.float64]  # (M,) rad
    height: NDArray[np.float64]  # (M,) m
    kind: NDArray[np.intp]  # (M,) 0 obstacle, 1 blue goal, 2 yellow goal

    def corners(self) -> NDArray[np.float64]:
        """(M, 4, 2) footprint corners, counter-clockwise."""
        return box_corners(self.centers, 2 * self.half, self.yaw)


def scene_boxes(layout: Layout, goals: bool = True) -> BoxSet:
    """The layout's obstacles and (when ``goals``) the goals' walls as one :class:`BoxSet`."""
    parts = layout.field.goal_boxes() if goals else []
    n = layout.n
    centers = [layout.centers] + [g[1][None, :] for g in parts]
    half = [np.full((n, 2), layout.size / 2)] + [g[2][None, :] / 2 for g in parts]
    return BoxSet(
        centers=np.concatenate(centers).reshape(-1, 2),
        half=np.concatenate(half).reshape(-1, 2),
        yaw=np.concatenate([layout.yaw, np.zeros(len(parts))]),
        height=np.concatenate([np.full(n, layout.height), [g[3] for g in parts]]),
        kind=np.concatenate([np.zeros(n, dtype=np.intp),
                             [1 if g[0] == "blue" else 2 for g in parts]]).astype(np.intp),
    )


@dataclass(frozen=True, eq=False)
class FloorTexture:
    """Top-down material-code texture of the floor: texel (row i, col j) is the world point
    (x0 + j res, y0 + i res); everything beyond it is floor off the carpet."""

    codes: NDArray[np.uint8]  # (rows, cols)
    x0: float  # m
    y0: float  # m
    resolution: float  # m per texel

    @functools.cached_property
    def lookup(self) -> tuple[NDArray[np.uint8], int, int]:
        """(the texels of ``codes`` within the bounding box of those not off the carpet, its
        first row, its first column): what the pixel pass reads (beyond it lies floor off the
        carpet, as beyond ``codes``; a smaller table stays in the cache)."""
        rows = np.flatnonzero((self.codes != M_OFF_CARPET).any(axis=1))
        cols = np.flatnonzero((self.codes != M_OFF_CARPET).any(axis=0))
        if rows.size == 0:
            return np.full((1, 1), M_OFF_CARPET, dtype=np.uint8), 0, 0
        part = np.ascontiguousarray(self.codes[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1])
        part.setflags(write=False)
        return part, int(rows[0]), int(cols[0])


def floor_texture(fs: FieldSpec, resolution: float = 0.01, margin: float = 1.5,
                  clutter: np.random.Generator | None = None) -> FloorTexture:
    """Draw the carpet and its markings (``fs.markings()``) into a texture, ``margin`` m of
    off-carpet floor around it; with a ``clutter`` generator, dark clutter (ellipses 5-40 cm)
    on the floor beyond the carpet's long sides (from 0.15 m off its edge)."""
    x0 = -fs.carpet_length / 2 - margin
    y0 = -fs.carpet_width / 2 - margin
    cols = int(np.ceil((fs.carpet_length + 2 * margin) / resolution)) + 1
    rows = int(np.ceil((fs.carpet_width + 2 * margin) / resolution)) + 1
    tex = np.full((rows, cols), M_OFF_CARPET, dtype=np.uint8)
    shift = 4  # sub-texel precision of cv2 drawing

    def pts(p: NDArray[np.float64]) -> NDArray[np.int32]:
        q = np.column_stack([(p[:, 0] - x0) / resolution, (p[:, 1] - y0) / resolution])
        return np.rint(q * (1 << shift)).astype(np.int32)

    hl, hw = fs.carpet_length / 2, fs.carpet_width / 2
    carpet = np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]])
    cv2.fillPoly(tex, [pts(carpet)], M_CARPET, lineType=cv2.LINE_8, shift=shift)
    thickness = max(1, int(round(fs.line_width / resolution)))
    for colour, line in fs.markings():
        code = M_RED if colour == "red" else M_WHITE
        closed = bool(np.allclose(line[0], line[-1]))
        cv2.polylines(tex, [pts(line)], closed, code, thickness=thickness, lineType=cv2.LINE_8,
                      shift=shift)
    if clutter is not None:
        for side in (-1.0, 1.0):
            n = int(clutter.integers(14, 24))
            xs = clutter.uniform(-hl - margin, hl + margin, n)
            ys = side * (hw + clutter.uniform(0.2, min(margin, 1.5), n))
            for x, y in zip(xs, ys):
                ax = clutter.uniform(0.05, 0.4, 2) / resolution / 2
                c = (int(round((x - x0) / resolution)), int(round((y - y0) / resolution)))
                cv2.ellipse(tex, c, (int(ax[0]) + 1, int(ax[1]) + 1), float(clutter.uniform(0, 180)), 0, 360,
                            M_CLUTTER, -1)
    tex.setflags(write=False)
    return FloorTexture(tex, x0, y0, resolution)


def floor_gain_texture(tex: FloorTexture, layout: Layout, options: RenderOptions, rng: np.random.Generator
                       ) -> NDArray[np.float32] | None:
    """World-fixed brightness gain of the floor on ``tex``'s grid: carpet mottling (smooth noise
    of relative std ``options.carpet_texture``, 2-4 cm grain) times soft shadows (down to
    ``1 - options.shadow`` at a box's edge, fading over ``options.shadow_radius``). None when
    both are off."""
    if options.carpet_texture <= 0 and options.shadow <= 0:
        return None
    rows, cols = tex.codes.shape
    gain = np.ones((rows, cols), dtype=np.float32)
    if options.carpet_texture > 0:
        noise = rng.standard_normal((rows, cols)).astype(np.float32)
        noise = cv2.GaussianBlur(noise, (0, 0), 0.02 / tex.resolution)
        noise += 0.5 * cv2.GaussianBlur(rng.standard_normal((rows, cols)).astype(np.float32), (0, 0),
                                        0.01 / tex.resolution)
        noise /= max(float(noise.std()), 1e-9)
        gain *= np.clip(1.0 + options.carpet_texture * noise, 0.3, 1.7)
    if options.shadow > 0 and layout.n:
        shade = np.zeros((rows, cols), dtype=np.float32)
        for c in layout.corners():
            q = np.column_stack([(c[:, 0] - tex.x0) / tex.resolution, (c[:, 1] - tex.y0) / tex.resolution])
            cv2.fillPoly(shade, [np.rint(q * 16).astype(np.int32)], 1.0, lineType=cv2.LINE_8, shift=4)
        sigma = max(options.shadow_radius / tex.resolution / 2.0, 0.5)
        soft = cv2.GaussianBlur(shade, (0, 0), sigma)
        gain *= 1.0 - options.shadow * np.clip(2.0 * soft, 0.0, 1.0)
    gain.setflags(write=False)
    return gain


@dataclass(frozen=True, eq=False)
class RobotParts:
    """The robot's own pixels in a realistic camera (drawn once from the seed): material codes
    (H, W) uint8, 0 where the robot is not seen, M_BODY / M_BODY_DARK / M_MOUNT where it is."""

    codes: NDArray[np.uint8]

    @property
    def mask(self) -> NDArray[np.bool_]:
        return self.codes > 0


def robot_parts(cal: Calibration, options: RenderOptions, rng: np.random.Generator) -> RobotParts | None:
    """The irregular body, the rod and the struts of ``options`` for ``cal``'s image (None
    when the options ask for none of them). The body: a closed outline r(phi) = R (1 + e
    sum_k a_k cos(k phi + p_k)), k = 2..5, around a centre ``body_offset_px`` off the axis,
    with a dark chassis ring and a lighter centre; the rod: a band from the centre out to the
    mirror rim at a random angle; each strut: a straight band across the mirror disc at
    30-75 % of the rim radius from the centre. Everything stays inside the mirror disc."""
    o = options
    if o.body_radius_px <= 0 and o.rod_width_px <= 0 and o.struts == 0:
        return None
    h, w = cal.shape
    codes = np.zeros((h, w), dtype=np.uint8)
    scale = 16  # cv2 sub-pixel shift 4

    def poly(pts: NDArray[np.float64]) -> NDArray[np.int32]:
        return np.rint(pts * scale).astype(np.int32)

    ro = cal.outer_radius_px
    if o.struts:
        for _ in range(o.struts):
            a = rng.uniform(0, np.pi)
            d = rng.uniform(0.3, 0.75) * ro
            n = np.array([np.cos(a), np.sin(a)])
            t = np.array([-n[1], n[0]])
            half = np.sqrt(max(ro * ro - d * d, 1.0)) + 2
            p0 = np.array([cal.cx, cal.cy]) + d * n - half * t
            p1 = np.array([cal.cx, cal.cy]) + d * n + half * t
            cv2.line(codes, tuple(poly(p0)), tuple(poly(p1)), M_MOUNT,
                     thickness=max(1, int(round(o.strut_width_px))), lineType=cv2.LINE_8, shift=4)
    if o.rod_width_px > 0:
        a = rng.uniform(-np.pi, np.pi)
        d = np.array([np.cos(a), np.sin(a)])
        cv2.line(codes, tuple(poly(np.array([cal.cx, cal.cy]))), tuple(poly(np.array([cal.cx, cal.cy]) + (ro + 2) * d)),
                 M_MOUNT, thickness=max(1, int(round(o.rod_width_px))), lineType=cv2.LINE_8, shift=4)
    if o.body_radius_px > 0:
        phi = np.linspace(0, 2 * np.pi, 361)[:-1]
        k = np.arange(2, 6)
        amp = rng.uniform(0.3, 1.0, k.size) / k
        ph = rng.uniform(0, 2 * np.pi, k.size)
        wobble = (amp[:, None] * np.cos(k[:, None] * phi[None, :] + ph[:, None])).sum(axis=0)
        wobble /= max(float(np.abs(wobble).max()), 1e-9)
        r = o.body_radius_px * (1.0 + o.body_irregularity * wobble)
        off_a = rng.uniform(-np.pi, np.pi)
        c = np.array([cal.cx, cal.cy]) + o.body_offset_px * np.array([np.cos(off_a), np.sin(off_a)])
        outline = np.column_stack([c[0] + r * np.cos(phi), c[1] + r * np.sin(phi)])
        cv2.fillPoly(codes, [poly(outline)], M_BODY_DARK, lineType=cv2.LINE_8, shift=4)
        inner = np.column_stack([c[0] + 0.6 * r * np.cos(phi), c[1] + 0.6 * r * np.sin(phi)])
        cv2.fillPoly(codes, [poly(inner)], M_BODY, lineType=cv2.LINE_8, shift=4)
    v, u = np.mgrid[0:h, 0:w]
    codes[np.hypot(u - cal.cx, v - cal.cy) > ro] = 0
    codes.setflags(write=False)
    return RobotParts(codes)


WALL_BINS = 4096  # azimuth bins of the wall texture
GAIN_ONE = 128.0  # a gain of 1 in the 8-bit gain images (cv2.multiply with scale 1 / GAIN_ONE)


def wall_texture(params: tuple[float, float, float]) -> NDArray[np.float32]:
    """(WALL_BINS,) brightness gain of the walls by world azimuth bin: panels (``params`` =
    (count, phase, doorway azimuth)) in two tones with soft edges, and a dark doorway."""
    n, phase, door = params
    az = (np.arange(WALL_BINS) + 0.5) * (2 * np.pi / WALL_BINS) - np.pi
    s_ = np.sin(n * az + phase)
    g = 0.75 + 0.25 * np.sign(s_) * np.minimum(np.abs(s_) * 4, 1)
    g = np.where(np.abs(((az - door + np.pi) % (2 * np.pi)) - np.pi) < 0.12, 0.25, g)
    return g.astype(np.float32)


def material_tables(palette: Palette = PALETTE, specular: float = 0.0) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """(colour table (256, 1, 3) BGR for ``cv2.LUT``, label table (256,)) of the material codes.

    Vertical box faces get N_SHADES levels from 0.62 to 1.0 of their colour, top faces 1.15.
    ``specular`` (0..1) adds a highlight to the black boxes' two most lit face shades and their
    tops: up to ``specular * 110`` grey levels (a glossy surface reflecting the room's light)."""
    colours = np.zeros((256, 3), dtype=float)
    labels = np.zeros(256, dtype=np.uint8)
    plain = ((M_RIM, RIM_RGB, Label.OUTSIDE), (M_BODY, palette.robot, Label.BODY),
             (M_BACKGROUND, palette.background, Label.BACKGROUND), (M_FLOOR, palette.carpet, Label.FLOOR),
             (M_CARPET, palette.carpet, Label.FLOOR), (M_WHITE, palette.white, Label.WHITE_LINE),
             (M_RED, palette.red, Label.BOUNDARY), (M_OFF_CARPET, palette.floor, Label.FLOOR),
             (M_MARKER, MARKER_RGB, Label.MARKER), (M_BODY_DARK, BODY_DARK_RGB, Label.BODY),
             (M_MOUNT, MOUNT_RGB, Label.MOUNT), (M_CLUTTER, CLUTTER_RGB, Label.CLUTTER))
    for code, rgb, label in plain:
        colours[code] = rgb
        labels[code] = label
    boxes = ((M_OBSTACLE, palette.obstacle, Label.OBSTACLE), (M_GOAL_BLUE, palette.blue, Label.GOAL_BLUE),
             (M_GOAL_YELLOW, palette.yellow, Label.GOAL_YELLOW))
    for base, rgb, label in boxes:
        for level in range(N_SHADES + 1):
            gain = 1.15 if level == N_SHADES else 0.62 + 0.38 * level / (N_SHADES - 1)
            colours[base + level] = np.asarray(rgb, dtype=float) * gain
            if base == M_OBSTACLE and specular > 0 and level >= N_SHADES - 2:
                colours[base + level] += specular * (110.0 if level == N_SHADES else 80.0 + 15.0 * (level - N_SHADES + 2))
            labels[base + level] = label
    bgr = np.clip(np.rint(colours[:, ::-1]), 0, 255).astype(np.uint8).reshape(256, 1, 3)
    return bgr, labels


# -- per-frame work -----------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def slope_key(slope: NDArray[np.float64]) -> NDArray[np.float64]:
    """Monotone map of a ray's slope (vertical over horizontal, -inf..inf) into (-1, 1): the
    within-bin sort key of pixels and break points (cheaper than the elevation's arctan; compiled,
    for a number or an array)."""
    return slope / (1.0 + np.abs(slope))


def face_shades(boxes: BoxSet) -> NDArray[np.intp]:
    """(M, 4) shade level (0..N_SHADES-1) of each box's faces with outward normals along its own
    -x, +x, -y, +y, lit from ``LIGHT_DIRECTION`` (world)."""
    normals = np.array([np.pi, 0.0, -np.pi / 2, np.pi / 2])[None, :] + boxes.yaw[:, None]
    cos_light = np.cos(normals - LIGHT_DIRECTION)
    return np.rint((cos_light + 1.0) * 0.5 * (N_SHADES - 1)).astype(np.intp)


def box_intervals(boxes: BoxSet, origin: NDArray[np.float64], world_angles: NDArray[np.float64]
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """2-D slab test of rays from ``origin`` (2,) at ``world_angles`` (B,) rad against the M box
    footprints (every ray against every box: the plain form, kept for tests).

    Returns the entry and exit distances ``t_in``, ``t_out`` (B, M) m along each ray (``inf``
    where it misses the box or the box lies behind) and which face it enters by, (B, M) in
    0..3 (the box's -x, +x, -y, +y face, see :func:`face_shades`).
    """
    wa = np.asarray(world_angles, dtype=float)
    n, m = wa.shape[0], boxes.centers.shape[0]
    box = np.tile(np.arange(m), n)
    t_in, t_out, face = _slab(boxes, origin, np.repeat(wa, m), box)
    return t_in.reshape(n, m), t_out.reshape(n, m), face.reshape(n, m)


def _slab(boxes: BoxSet, origin: NDArray[np.float64], angle: NDArray[np.float64],
          box: NDArray[np.intp]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """Slab test of rays (world ``angle`` (N,) rad) from ``origin`` against ``box`` (N,) indices:
    the sines and cosines by numpy (the boxes' own once a box: numpy's are the same value by
    value whatever the array), the rest compiled (:func:`_slab_pairs`)."""
    yaw = boxes.yaw[box]
    return _slab_pairs(np.asarray(origin, dtype=np.float64), boxes.centers, boxes.half, box, np.cos(boxes.yaw)[box],
                       np.sin(boxes.yaw)[box], np.cos(angle - yaw), np.sin(angle - yaw))


@njit(cache=True, nogil=True, inline="always")
def _fmin(a: float, b: float) -> float:
    """``np.fmin``: the smaller, a NaN only where both are."""
    return b if a != a or b < a else a


@njit(cache=True, nogil=True, inline="always")
def _fmax(a: float, b: float) -> float:
    """``np.fmax``: the larger, a NaN only where both are."""
    return b if a != a or b > a else a


@njit(cache=True, nogil=True, error_model="numpy")
def _slab_pairs(origin: NDArray[np.float64], centers: NDArray[np.float64], half: NDArray[np.float64],
                box: NDArray[np.intp], cy: NDArray[np.float64], sy: NDArray[np.float64], dx: NDArray[np.float64],
                dy: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """:func:`_slab` pair by pair: ray ``i`` from ``origin`` against box ``box[i]`` (its yaw's cosine
    and sine ``cy``, ``sy``; the ray's direction in the box's frame ``dx``, ``dy``). In the box's
    frame the ray enters each slab at ``(-h - o) / d`` or ``(h - o) / d`` (the nearer), the box at
    the later entry and leaves it at the earlier exit (a ray parallel to a slab gives NaN, 0 *
    inf, only on the slab's plane, which fmin/fmax pass over); a hit enters before it leaves, in
    front of the origin. ``t_in``, ``t_out`` inf where the ray misses; the face entered by (the
    box's -x, +x, -y, +y: 0..3)."""
    n = box.shape[0]
    t_in = np.empty(n)
    t_out = np.empty(n)
    face = np.empty(n, dtype=np.intp)
    for i in range(n):
        m = box[i]
        rx, ry = origin[0] - centers[m, 0], origin[1] - centers[m, 1]
        ox = cy[i] * rx + sy[i] * ry  # ray origin in the box's frame
        oy = -sy[i] * rx + cy[i] * ry
        hx, hy = half[m, 0], half[m, 1]
        inv_x, inv_y = 1.0 / dx[i], 1.0 / dy[i]
        ax, bx = (-hx - ox) * inv_x, (hx - ox) * inv_x
        ay, by = (-hy - oy) * inv_y, (hy - oy) * inv_y
        txmin, tymin = _fmin(ax, bx), _fmin(ay, by)
        enter = _fmax(txmin, tymin)
        leave = _fmin(_fmax(ax, bx), _fmax(ay, by))
        hit = enter <= leave and enter > 0.0
        t_in[i] = enter if hit else np.inf
        t_out[i] = leave if hit else np.inf
        face[i] = (1 if dx[i] < 0 else 0) if txmin >= tymin else (3 if dy[i] < 0 else 2)
    return t_in, t_out, face


@dataclass(frozen=True, eq=False)
class BinHits:
    """The boxes met along each azimuth bin, nearest first: (B, K) arrays, K the most boxes
    any bin meets (``t_in`` inf and ``box`` -1 in unused slots)."""

    t_in: NDArray[np.float64]  # (B, K) m, entry distance
    t_out: NDArray[np.float64]  # (B, K) m, exit distance
    box: NDArray[np.intp]  # (B, K) index into the BoxSet
    face: NDArray[np.intp]  # (B, K) entry face 0..3


def bin_hits(boxes: BoxSet, origin: NDArray[np.float64], theta: float, n_bins: int,
             corners: NDArray[np.float64] | None = None) -> BinHits:
    """Boxes met along the ``n_bins`` robot-frame azimuths ``b * 2 pi / n_bins`` from ``origin``
    (2,) world m with heading ``theta`` rad, nearest first (``corners``: ``boxes.corners()``,
    when the caller keeps them).

    Only the bins each box subtends (from its corners, one bin of margin) are tested, so the
    cost grows with the boxes' angular size, not bins x boxes (:func:`bin_candidates`); the hits
    then go into each bin's slots, nearest first (:func:`_bin_slots`, compiled).
    """
    if boxes.centers.shape[0] == 0:
        return _empty_hits(n_bins)
    return BinHits(*_bin_slots(*bin_candidates(boxes, origin, theta, n_bins, corners), n_bins))


def bin_candidates(boxes: BoxSet, origin: NDArray[np.float64], theta: float, n_bins: int,
                   corners: NDArray[np.float64] | None = None
                   ) -> tuple[NDArray[np.int64], NDArray[np.intp], NDArray[np.float64], NDArray[np.float64],
                              NDArray[np.intp]]:
    """The slab test of each (at least one) box against the bins it subtends: (bin, box,
    ``t_in``, ``t_out``, face) of every pair tested, ``t_in`` inf where the ray misses."""
    step = 2 * np.pi / n_bins
    corners = (boxes.corners() if corners is None else corners) - origin  # (M, 4, 2)
    centre = boxes.centers - origin
    a_c = np.arctan2(centre[:, 1], centre[:, 0])
    rel = (np.arctan2(corners[..., 1], corners[..., 0]) - a_c[:, None] + np.pi) % (2 * np.pi) - np.pi
    b, box, angle = _bin_pairs(a_c, rel, float(theta), step, n_bins)
    t_in, t_out, face = _slab(boxes, origin, angle, box)
    return b, box, t_in, t_out, face


@njit(cache=True, nogil=True)
def _bin_pairs(a_c: NDArray[np.float64], rel: NDArray[np.float64], theta: float, step: float, n_bins: int
               ) -> tuple[NDArray[np.int64], NDArray[np.intp], NDArray[np.float64]]:
    """The (bin, box) pairs :func:`bin_candidates` tests and each bin's world angle ``b * step +
    theta``: box j (centre azimuth ``a_c[j]``, its corners ``rel[j]`` rad about it) against the
    bins from one before the floor of its smallest corner azimuth to one after the ceiling of its
    largest (robot frame), at most ``n_bins``, wrapped."""
    m = a_c.shape[0]
    b_lo = np.empty(m, dtype=np.int64)
    counts = np.empty(m, dtype=np.int64)
    for j in range(m):
        lo = hi = rel[j, 0]
        for c in range(1, rel.shape[1]):
            lo = min(lo, rel[j, c])
            hi = max(hi, rel[j, c])
        b_lo[j] = np.int64(np.floor((a_c[j] + lo - theta) / step)) - 1
        counts[j] = min(np.int64(np.ceil((a_c[j] + hi - theta) / step)) + 1 - b_lo[j] + 1, n_bins)
    total = counts.sum()
    b = np.empty(total, dtype=np.int64)
    box = np.empty(total, dtype=np.intp)
    angle = np.empty(total)
    k = 0
    for j in range(m):
        for i in range(counts[j]):
            b[k] = (b_lo[j] + i) % n_bins
            box[k] = j
            angle[k] = b[k] * step + theta
            k += 1
    return b, box, angle


@njit(cache=True, nogil=True)
def _bin_slots(b: NDArray[np.int64], box: NDArray[np.intp], t_in: NDArray[np.float64], t_out: NDArray[np.float64],
               face: NDArray[np.intp], n_bins: int
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp], NDArray[np.intp]]:
    """The slab test's hits (bin ``b``, ``box``, ``t_in``, ``t_out``, ``face``; misses with
    ``t_in`` inf) into (B, K) slots, each bin's nearest first, a tie of ``t_in`` in the hits'
    order (as a stable sort by bin, then ``t_in``, gives them); K the most hits of a bin."""
    count = np.zeros(n_bins, dtype=np.int64)
    for i in range(b.shape[0]):
        if np.isfinite(t_in[i]):
            count[b[i]] += 1
    k = count.max() if n_bins else 0
    out_in = np.full((n_bins, k), np.inf)
    out_out = np.full((n_bins, k), np.inf)
    out_box = np.full((n_bins, k), -1, dtype=np.intp)
    out_face = np.zeros((n_bins, k), dtype=np.intp)
    count[:] = 0
    for i in range(b.shape[0]):
        t = t_in[i]
        if not np.isfinite(t):
            continue
        row = b[i]
        j = count[row]
        count[row] = j + 1
        while j > 0 and out_in[row, j - 1] > t:  # insertion: the nearer ones first, ties kept in order
            out_in[row, j] = out_in[row, j - 1]
            out_out[row, j] = out_out[row, j - 1]
            out_box[row, j] = out_box[row, j - 1]
            out_face[row, j] = out_face[row, j - 1]
            j -= 1
        out_in[row, j] = t
        out_out[row, j] = t_out[i]
        out_box[row, j] = box[i]
        out_face[row, j] = face[i]
    return out_in, out_out, out_box, out_face


def _empty_hits(n_bins: int) -> BinHits:
    return BinHits(np.full((n_bins, 0), np.inf), np.full((n_bins, 0), np.inf),
                   np.zeros((n_bins, 0), dtype=np.intp), np.zeros((n_bins, 0), dtype=np.intp))


def bin_materials(boxes: BoxSet, hits: BinHits, shades: NDArray[np.intp], focus_height: float
                  ) -> tuple[NDArray[np.float64], NDArray[np.uint8]]:
    """Break points (B, J) (:func:`slope_key` of ray slopes, ascending) and the materials
    (B, J + 1) of the runs below, between and above them, along each azimuth bin.

    Seen from the mirror focus at height H, a box of height h entered at ``t_in`` covers the
    slopes ``-H / t_in`` (its foot) to ``(h - H) / t_in`` (its top edge), and, when h < H, up to
    ``(h - H) / t_out`` (its top face). The nearest box covering a slope is seen; where none
    does, the floor below the horizon (slope < 0) and the background above it.

    Each bin's row: its K slots' three slopes (an unused slot's at the key 1.5, beyond every
    pixel's) and the horizon 0, sorted; each run's material is the one seen at the run's middle
    (the boxes painted far to near). Compiled (:func:`_bin_materials`); the tests hold it to
    the same rule written in numpy over all bins at once.
    """
    base = np.asarray(BOX_CLASS_BASE, dtype=np.intp)[boxes.kind]
    return _bin_materials(hits.t_in, hits.t_out, hits.box, hits.face, boxes.height, base, shades,
                          float(focus_height))


@njit(cache=True, nogil=True)
def _bin_materials(t_in: NDArray[np.float64], t_out: NDArray[np.float64], box: NDArray[np.intp],
                   face: NDArray[np.intp], height: NDArray[np.float64], base: NDArray[np.intp],
                   shades: NDArray[np.intp], focus_height: float) -> tuple[NDArray[np.float64], NDArray[np.uint8]]:
    """:func:`bin_materials` bin by bin (``base`` (M,) each box's material base).

    Only a bin's ``kb`` used slots (the first ones) are sorted and painted: an unused slot's
    three break points (the key 1.5) sort after every used one (at most 1) and cover no used run,
    so the run after the last used break point and the last run (middles above 1) show the
    background, and each empty run between two unused break points (middle 1.5) the nearest
    unused slot's face, the material the painter's algorithm over all K slots gives there (kept,
    so that the rows stay those of the plain form)."""
    n_bins, k = t_in.shape
    dummy = 1.5  # key beyond every pixel's (< 1): an empty run at the bin's end
    n_bp = 3 * k + 1
    bp_all = np.full((n_bins, n_bp), dummy)
    bp_all[:, 0] = 0.0
    mats_all = np.full((n_bins, n_bp + 1), M_BACKGROUND, dtype=np.uint8)
    mats_all[:, 0] = M_FLOOR
    lo, face_hi, hi = np.empty(k), np.empty(k), np.empty(k)
    side, top = np.empty(k, dtype=np.intp), np.empty(k, dtype=np.intp)
    row = np.empty(n_bp)
    for b in range(n_bins):
        if k == 0 or box[b, 0] < 0:  # no box: floor up to the horizon, background above it
            continue
        kb = 0
        while kb < k and box[b, kb] >= 0:
            kb += 1
        for q in range(kb):
            bx = box[b, q]
            hmh = height[bx] - focus_height
            lo[q] = slope_key(-focus_height / t_in[b, q])
            face_hi[q] = slope_key(hmh / t_in[b, q])
            hi[q] = slope_key(hmh / t_out[b, q]) if hmh < 0 else face_hi[q]
            side[q] = base[bx] + shades[bx, face[b, q]]
            top[q] = base[bx] + N_SHADES
        n_real = 3 * kb + 1
        row[:kb] = lo[:kb]
        row[kb:2 * kb] = face_hi[:kb]
        row[2 * kb:3 * kb] = hi[:kb]
        row[3 * kb] = 0.0
        for i in range(1, n_real):  # sorted by insertion (a few values: several times faster than row.sort())
            v = row[i]
            j = i
            while j > 0 and row[j - 1] > v:
                row[j] = row[j - 1]
                j -= 1
            row[j] = v
        row[n_real:] = dummy
        for i in range(n_bp + 1 if kb == k else n_real):  # the runs up to the last used break point (all, if no slot is unused)
            mid = 0.5 * ((-1.0 if i == 0 else row[i - 1]) + (1.0 if i == n_bp else row[i]))
            m = M_FLOOR if mid < 0 else M_BACKGROUND
            for q in range(kb - 1, -1, -1):  # painter's algorithm over the depth layers, far to near
                if mid >= lo[q] and mid <= hi[q]:
                    m = top[q] if mid > face_hi[q] else side[q]
            mats_all[b, i] = m
        if kb < k:  # after the last used break point and the last run: background; between the unused ones (empty)
            unused = base[0] + shades[0, face[b, kb]]
            for i in range(n_real + 1, n_bp):
                mats_all[b, i] = unused
        bp_all[b] = row
    return bp_all, mats_all


ROUND_EVEN = 1.5 * 2.0**52  # (x + ROUND_EVEN) - ROUND_EVEN: x rounded to the nearest integer, ties to even


@intrinsic
def fma32(typingctx, a, b, c):
    """``a * b + c`` in float32 rounded once (LLVM's fused multiply-add), in compiled code: what
    ``cv2.addWeighted`` computes on float32 images, ``fma(x, alpha, fma(y, beta, gamma))`` with
    its scalars rounded to float32 (tests/test_render_kernels.py holds the pixel pass's floor maps
    to cv2's)."""
    f32 = types.float32
    if not (a == f32 and b == f32 and c == f32):
        return None

    def codegen(context, builder, signature, args):
        fn = builder.module.declare_intrinsic("llvm.fma", [ir.FloatType()],
                                              ir.FunctionType(ir.FloatType(), [ir.FloatType()] * 3))
        return builder.call(fn, args)

    return f32(f32, f32, f32), codegen


def _pixel_pass(n_ch: int) -> Callable[..., None]:
    """The pixel pass writing ``n_ch`` values a pixel (:func:`fill_colours`: 3, :func:`fill_codes`:
    1), compiled for that count (a constant: a loop over the values known only at run time
    costs the pass several times over)."""

    @njit(cache=True, nogil=True)
    def fill(spans: NDArray[np.int32], keys: NDArray[np.float64], flat_index: NDArray[np.int32],
             bin_start: NDArray[np.intp], bp: NDArray[np.float64], mats: NDArray[np.uint8], floor_x: NDArray[np.float32],
             floor_y: NDArray[np.float32], coef: NDArray[np.float32], texture: NDArray[np.uint8], row0: int, col0: int,
             lut: NDArray[np.uint8], out: NDArray[np.uint8]) -> None:
        tex_rows, tex_cols = texture.shape
        ax, bx, gx, ay, by, gy = coef[0], coef[1], coef[2], coef[3], coef[4], coef[5]
        for s in range(spans.shape[0]):  # the image, run by run: the floor, the background, rim and body
            q0, n, code, p0 = spans[s, 0], spans[s, 1], spans[s, 2], spans[s, 3]
            if code == M_FLOOR:
                for i in range(n):
                    fx, fy = floor_x[p0 + i], floor_y[p0 + i]
                    map_x = fma32(fx, ax, fma32(fy, bx, gx))
                    map_y = fma32(fx, ay, fma32(fy, by, gy))
                    col = ((np.float64(map_x) + ROUND_EVEN) - ROUND_EVEN) - col0
                    row = ((np.float64(map_y) + ROUND_EVEN) - ROUND_EVEN) - row0
                    c = M_OFF_CARPET
                    if 0.0 <= col < tex_cols and 0.0 <= row < tex_rows:
                        c = texture[int(row), int(col)]
                    q = n_ch * (q0 + i)
                    for ch in range(n_ch):
                        out[q + ch] = lut[c, ch]
            else:
                for i in range(n):
                    q = n_ch * (q0 + i)
                    for ch in range(n_ch):
                        out[q + ch] = lut[code, ch]
        j_max = bp.shape[1]
        if j_max == 1:
            return
        for b in range(bp.shape[0]):  # then the boxes, bin by bin
            if bp[b, 1] > 1.0:
                continue
            start = 4.0 * b + 2.0
            i, end = bin_start[b], bin_start[b + 1]
            for r in range(j_max + 1):
                hi = end
                last = r == j_max or bp[b, r] > 1.0  # beyond every key: this run ends the bin, the later ones are empty
                if not last:  # where run r + 1 starts: the first key at or above its start, by bisection
                    lo, t = i, start + bp[b, r]
                    while lo < hi:
                        mid = (lo + hi) // 2
                        if t <= keys[mid]:
                            hi = mid
                        else:
                            lo = mid + 1
                m = mats[b, r]
                if m != M_FLOOR and m != M_BACKGROUND:
                    for k in range(i, hi):
                        q = n_ch * flat_index[k]
                        for ch in range(n_ch):
                            out[q + ch] = lut[m, ch]
                if last:
                    break
                i = hi

    return fill


fill_colours = _pixel_pass(3)
fill_colours.__doc__ = """Steps 3 and 4 of the module docstring, compiled: every pixel's material seen from a
pose, as ``lut[code]`` (``lut`` (256, 3): BGR colours) into the flat ``out`` (H * W * 3).

First the image row by row, each run of :attr:`CameraGeometry.spans` in turn: below the horizon
the floor, each pixel's code the texture's at its map point, the column ``map_x = coef[0] fx +
coef[1] fy + coef[2]`` and the row ``map_y = coef[3] fx + coef[4] fy + coef[5]`` of its packed
floor point ``fx = floor_x[p]``, ``fy = floor_y[p]`` (as :meth:`OmniCamera.floor_maps` gives them,
rounded as ``cv2.addWeighted`` rounds, :func:`fma32`): the nearest texel, ties to even, off the carpet beyond the texture, as ``cv2.remap`` with
``INTER_NEAREST`` and a constant border gives (the rounding: adding and taking off 1.5 * 2**52 in
float64 leaves the nearest integer, ties to even, several times faster than ``np.rint`` here;
tests/test_render_kernels.py holds it to cv2); ``texture`` is the part of the whole one from
row ``row0``, column ``col0`` on (:attr:`FloorTexture.lookup`); elsewhere the run's own code (the background
above the horizon, the rim, the body). Then the boxes, over the pixels in key order
(``keys``, ``flat_index``, ``bin_start``), bin by bin: bin b's runs of :func:`bin_materials`
(break points ``bp`` (B, J), materials ``mats`` (B, J + 1)) start at the keys ``4 b`` (material
``mats[b, 0]``) and ``4 b + 2 + bp[b, j]`` (``mats[b, j + 1]``), ascending, and a pixel takes the
run of the last start at or below its key, as a ``searchsorted`` of the starts into the sorted
keys gives; each run's end is found by bisection and only a box's runs are written (a floor run
lies below the horizon, a background run above it: both drawn already); a run whose end lies
beyond every key (an unused slot's 1.5) ends the bin. A bin that meets no box (one break point,
or the second beyond every key) is passed over."""
fill_codes = _pixel_pass(1)
fill_codes.__doc__ = """:func:`fill_colours` with ``lut`` (256, 1) and ``out`` (H * W): a value a pixel (with
:data:`IDENTITY_LUT`, the material codes themselves)."""


IDENTITY_LUT = np.arange(256, dtype=np.uint8).reshape(256, 1)  # fill_codes's table for the codes themselves
IDENTITY_LUT.setflags(write=False)


def lighting_gain(shape: tuple[int, int], amplitude: float, rng: np.random.Generator,
                  centre: tuple[float, float] | None = None, radius: float | None = None
                  ) -> NDArray[np.float32]:
    """Smooth uneven-lighting gain (H, W), 1 +- ``amplitude`` inside the disc of ``radius`` px
    around ``centre`` (u, v) (the mirror; default: the image's inscribed circle): a linear
    gradient in a random direction plus a radial vignette around a random point, normalised to
    [-1, 1] over the disc."""
    h, w = shape
    cu0, cv0 = (w / 2, h / 2) if centre is None else centre
    rad = min(h, w) / 2 if radius is None else radius
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    u = (u - cu0) / rad
    v = (v - cv0) / rad
    disc = u * u + v * v <= 1.0
    a = rng.uniform(0, 2 * np.pi)
    grad = np.cos(a) * u + np.sin(a) * v
    cu, cv = rng.uniform(-0.4, 0.4, 2)
    vignette = -((u - cu) ** 2 + (v - cv) ** 2)
    mix = rng.uniform(0.3, 0.7)
    vg = vignette - vignette[disc].mean()
    g = mix * grad / max(float(np.abs(grad[disc]).max()), 1e-9)
    g = g + (1 - mix) * vg / max(float(np.abs(vg[disc]).max()), 1e-9)
    g = np.clip(g / max(float(np.abs(g[disc]).max()), 1e-9), -1.0, 1.0)
    return (1.0 + amplitude * g).astype(np.float32)


@functools.lru_cache(maxsize=1)
def _normal_quantiles() -> NDArray[np.float32]:
    """65536 standard-normal quantiles at probabilities (i + 0.5) / 65536 (read-only)."""
    from scipy.special import ndtri

    q = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)
    q.setflags(write=False)
    return q


def gaussian_noise(rng: np.random.Generator, shape: tuple[int, ...], std: float) -> NDArray[np.float32]:
    """Gaussian noise of ``std`` by inverse-transform sampling: uniform 16-bit integers from
    ``rng`` looked up in a table of normal quantiles (about 4x faster than
    ``rng.standard_normal`` on this machine; exact to 1/65536 in probability, tails cut at
    4.3 sigma)."""
    u = rng.integers(0, 65536, size=shape, dtype=np.uint16)
    noise = np.take(_normal_quantiles(), u)
    noise *= np.float32(std)
    return noise


def degrade(image: NDArray[np.uint8], options: RenderOptions, gain: NDArray[np.float32] | None,
            rng: np.random.Generator) -> NDArray[np.uint8]:
    """Blur (Gaussian, ``options.blur_sigma`` px), uneven lighting (``gain`` (H, W) or
    (H, W, 3)) and Gaussian sensor noise (``options.noise_std`` grey levels) on a BGR image.

    The blur comes first, on the 8-bit image (the gain field is smooth, so blurring before or
    after it differs by well under a grey level), then gain and noise in float, rounded and
    clipped to 0..255."""
    img = image
    if options.blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), options.blur_sigma)
    if gain is None and options.noise_std == 0:
        return img
    f = img.astype(np.float32)
    if gain is not None:
        f *= gain if gain.ndim == 3 else gain[..., None]
    if options.noise_std > 0:
        f += gaussian_noise(rng, f.shape, options.noise_std)
    f += np.float32(0.5)
    np.clip(f, 0, 255, out=f)
    return f.astype(np.uint8)


class OmniCamera:
    """The robot's omnidirectional camera over one layout.

    ``n_bins`` azimuth bins (default 2048) set the accuracy of silhouette edges (pi / n_bins
    rad). The uneven-lighting field is drawn once from ``options.seed``; sensor noise is drawn per
    frame from ``rng`` (or the camera's own generator seeded by ``options.seed``).
    """

    def __init__(self, cal: Calibration, layout: Layout, options: RenderOptions = RenderOptions(),
                 n_lines: int = 120, max_range: float = 4.0, n_bins: int = 2048) -> None:
        if not isinstance(cal, Calibration):
            raise TypeError(f"cal must be a Calibration, got {type(cal).__name__}")
        if not isinstance(layout, Layout):
            raise TypeError(f"layout must be a Layout, got {type(layout).__name__}")
        if not isinstance(options, RenderOptions):
            raise TypeError(f"options must be RenderOptions, got {type(options).__name__}")
        if not (np.isfinite(max_range) and max_range > 0):
            raise ValueError(f"max_range must be a positive number of m, got {max_range}")
        if isinstance(n_bins, bool) or not isinstance(n_bins, numbers.Integral) or n_bins < 360:
            raise ValueError(f"n_bins must be an integer >= 360, got {n_bins!r}")
        self.cal = cal
        self.layout = layout
        self.options = options
        self.n_lines = n_lines
        self.max_range = float(max_range)
        self.angles = line_angles(n_lines)
        self.geometry = camera_geometry(cal, int(n_bins))
        self.boxes = scene_boxes(layout)
        self._shades = face_shades(self.boxes)
        self._corners = self.boxes.corners()
        self._footprints = layout.corners()
        # their bounding boxes, 1 um wider (rounding): a pose outside them is inside no footprint
        self._footprint_lo = self._footprints.min(axis=1) - 1e-6
        self._footprint_hi = self._footprints.max(axis=1) + 1e-6
        light_seq, noise_seq, robot_seq, world_seq = np.random.SeedSequence(options.seed).spawn(4)
        world_rng = np.random.default_rng(world_seq)
        o = options
        # with surroundings, the floor reaches 5 m past the carpet (then walls), mottled like the carpet
        self.texture = floor_texture(layout.field, margin=5.0 if o.surroundings else 1.5,
                                     clutter=world_rng if o.surroundings else None)
        self._colour_lut, self._label_lut = material_tables(specular=o.specular)
        self._spans = near_floor_spans(self.geometry, self._far_floor())
        self._gain = None
        if options.lighting > 0:
            g = lighting_gain(cal.shape, options.lighting, np.random.default_rng(light_seq),
                              (cal.cx, cal.cy), cal.outer_radius_px)
            self._gain = np.ascontiguousarray(np.repeat(g[..., None], 3, axis=2))
        self._rng = np.random.default_rng(noise_seq)
        robot_rng = np.random.default_rng(robot_seq if o.camera_seed is None else o.camera_seed)
        self.robot = robot_parts(cal, o, robot_rng)
        self._floor_gain = floor_gain_texture(self.texture, layout, o, world_rng)
        self._wall = (float(world_rng.integers(6, 14)), float(world_rng.uniform(0, 2 * np.pi)),
                      float(world_rng.uniform(-np.pi, np.pi))) if o.surroundings else None
        self._lens = None  # (H, W, 3) float32: vignetting x tint, camera-fixed
        if o.vignetting > 0 or o.tint > 0:
            h, w = cal.shape
            v, u = np.mgrid[0:h, 0:w].astype(np.float32)
            rr = ((u - cal.cx) ** 2 + (v - cal.cy) ** 2) / np.float32(cal.outer_radius_px**2)
            vig = np.clip(1.0 - o.vignetting * rr, 0.05, 1.0)
            tint = 1.0 + o.tint * robot_rng.uniform(-1.0, 1.0, 3)
            tint /= tint.mean()
            self._lens = np.ascontiguousarray(vig[..., None] * tint[None, None, :].astype(np.float32))
        static = None
        if self._lens is not None:
            static = self._lens if self._gain is None else self._lens * self._gain
        elif self._gain is not None:
            static = self._gain
        self._static_gain = (None if static is None
                             else np.clip(static * GAIN_ONE + 0.5, 0, 255).astype(np.uint8))
        self._disc = (self.geometry.radius <= cal.outer_radius_px).view(np.uint8)
        self._realistic = bool(self.robot is not None or self._floor_gain is not None or self._wall is not None
                               or self._lens is not None or o.auto_exposure > 0 or o.motion_blur > 0
                               or o.jpeg_quality > 0)
        self._wall_px = None  # (flat index, azimuth bin, skirting) of the pixels that may see a wall
        if self._wall is not None:
            geo = self.geometry
            flat = geo.flat_index[geo.keys % 4.0 >= 2.0]  # rays above the horizon (slope key >= 0)
            uv = np.column_stack([flat % cal.image_width, flat // cal.image_width]).astype(float)
            ray = cal.pixel_to_ray(uv)
            horiz = np.hypot(ray[:, 0], ray[:, 1])
            with np.errstate(divide="ignore", invalid="ignore"):
                slope = np.where(horiz > 0, ray[:, 2] / horiz, 1e3)
            az_bin = np.floor((np.arctan2(ray[:, 1], ray[:, 0]) + np.pi) * (WALL_BINS / (2 * np.pi))).astype(np.intp)
            self._wall_px = (flat, az_bin, slope < 0.05)
            self._wall_tex = wall_texture(self._wall)
        self._last_pose: tuple[Pose2, float] | None = None

    def check_pose(self, pose: Pose2) -> None:
        """Raise ``ValueError`` if the camera cannot be at ``pose`` (off the carpet, or its centre
        inside an obstacle)."""
        if not isinstance(pose, Pose2):
            raise TypeError(f"pose must be a Pose2, got {type(pose).__name__}")
        fs = self.layout.field
        if abs(pose.x) > fs.carpet_length / 2 or abs(pose.y) > fs.carpet_width / 2:
            raise ValueError(f"pose ({pose.x:.3f}, {pose.y:.3f}) m lies off the "
                             f"{fs.carpet_length} m x {fs.carpet_width} m carpet")
        lo, hi = self._footprint_lo, self._footprint_hi
        near = (lo[:, 0] <= pose.x) & (pose.x <= hi[:, 0]) & (lo[:, 1] <= pose.y) & (pose.y <= hi[:, 1])
        if near.any() and points_in_polygons(pose.xy[None, :], self._footprints[near])[0].any():
            raise ValueError(f"pose ({pose.x:.3f}, {pose.y:.3f}) m lies inside an obstacle")

    def material_codes(self, pose: Pose2) -> NDArray[np.uint8]:
        """(H, W) material codes seen from ``pose`` (before colour, lighting and noise)."""
        return self._codes(pose)

    def labels(self, pose: Pose2) -> NDArray[np.uint8]:
        """(H, W) :class:`Label` image of the world seen from ``pose`` by the calibration's own
        camera (the clean camera's truth; a realistic camera's frame labels its body and mount too)."""
        return cv2.LUT(self.material_codes(pose), self._label_lut)

    def _far_floor(self) -> float:
        """m: from a pose on the carpet, a floor point farther than this lies off the part of the
        texture the pixel pass reads (more than two texels beyond it: the texture coordinates'
        rounding to float32 and to the nearest texel stay well within that), so it shows floor off
        the carpet: the farthest a point of the carpet is from a point of that part, two texels wider."""
        tex, fs = self.texture, self.layout.field
        part, row0, col0 = tex.lookup
        r = tex.resolution
        x_lo, x_hi = tex.x0 + (col0 - 2) * r, tex.x0 + (col0 + part.shape[1] + 1) * r
        y_lo, y_hi = tex.y0 + (row0 - 2) * r, tex.y0 + (row0 + part.shape[0] + 1) * r
        hl, hw = fs.carpet_length / 2, fs.carpet_width / 2
        return float(np.hypot(max(x_hi + hl, hl - x_lo), max(y_hi + hw, hw - y_lo)))

    def map_coefficients(self, pose: Pose2) -> NDArray[np.float32]:
        """(6,) float32: the texture coordinates of a robot-frame floor point (fx, fy) m seen from
        ``pose``, column ``c[0] fx + c[1] fy + c[2]`` and row ``c[3] fx + c[4] fy + c[5]`` (texels)."""
        tex = self.texture
        c, s, r = np.cos(pose.theta), np.sin(pose.theta), tex.resolution
        return np.array([c / r, -s / r, (pose.x - tex.x0) / r, s / r, c / r, (pose.y - tex.y0) / r], dtype=np.float32)

    def floor_maps(self, pose: Pose2) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """The texture coordinates (column, row maps for ``cv2.remap``) of the packed floor points
        (:class:`CameraGeometry`, raster order) seen from ``pose``: :meth:`map_coefficients` by
        ``cv2.addWeighted`` (what the pixel pass computes inline for the floor's pixels)."""
        geo, k = self.geometry, self.map_coefficients(pose).astype(float)
        fx, fy = geo.packed_floor_x, geo.packed_floor_y
        return cv2.addWeighted(fx, k[0], fy, k[1], k[2]), cv2.addWeighted(fx, k[3], fy, k[4], k[5])

    def _codes(self, pose: Pose2, coloured: bool = False) -> NDArray[np.uint8]:
        """The (H, W) material codes seen from ``pose``; when ``coloured``, the (H, W, 3) BGR image."""
        geo = self.geometry
        hits = bin_hits(self.boxes, pose.xy, pose.theta, geo.n_bins, self._corners)
        bp, mats = bin_materials(self.boxes, hits, self._shades, self.cal.focus_height)
        h, w = geo.base_codes.shape
        out = np.empty((h, w, 3) if coloured else (h, w), dtype=np.uint8)
        fill = fill_colours if coloured else fill_codes
        fs = self.layout.field
        on_carpet = abs(pose.x) <= fs.carpet_length / 2 and abs(pose.y) <= fs.carpet_width / 2
        fill(self._spans if on_carpet else geo.spans, geo.keys, geo.flat_index, geo.bin_start, bp, mats,
             geo.packed_floor_x.reshape(-1), geo.packed_floor_y.reshape(-1), self.map_coefficients(pose),
             *self.texture.lookup, self._colour_lut.reshape(256, 3) if coloured else IDENTITY_LUT, out.reshape(-1))
        return out

    def robot_mask(self) -> NDArray[np.bool_]:
        """(H, W) bool: the robot's own pixels in this camera's images (the body inside the
        calibration's inner radius, the realistic body, rod and struts): the truth a self-mask
        is compared with."""
        m = self.geometry.base_codes == M_BODY
        if self.robot is not None:
            m = m | self.robot.mask
        return m

    def _world_colours(self, pose: Pose2) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
        """BGR of the world seen from ``pose`` (floor gain and walls applied) and its codes."""
        codes = self._codes(pose)
        if self.robot is not None:
            codes = np.where(self.robot.codes > 0, self.robot.codes, codes)
        gain = None
        if self._floor_gain is not None:
            geo = self.geometry
            p = geo.raster_index.shape[0]
            g = cv2.remap(self._floor_gain, *self.floor_maps(pose), cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=1.0).reshape(-1)[:p]
            gain = np.ones(codes.size, dtype=np.float32)
            gain[geo.raster_index] = g
        if self._wall_px is not None:
            flat, az_bin, skirting = self._wall_px
            shift = int(np.floor(pose.theta * (WALL_BINS / (2 * np.pi))))
            wall = self._wall_tex.take(az_bin + shift, mode="wrap")
            wall = np.where(skirting, wall * np.float32(0.45), wall)  # a darker skirting band, same panels
            if gain is None:
                gain = np.ones(codes.size, dtype=np.float32)
            gain[flat] = wall
        image = cv2.applyColorMap(codes, self._colour_lut)
        if gain is None:
            return image, codes
        c = codes.reshape(-1)
        gain[(c < M_CARPET) & (c != M_BACKGROUND)] = 1.0  # boxes and the robot are not floor or wall
        g8 = np.clip(gain.reshape(codes.shape) * GAIN_ONE + 0.5, 0, 255).astype(np.uint8)
        return cv2.multiply(image, cv2.merge([g8, g8, g8]), scale=1.0 / GAIN_ONE), codes

    def _previous_velocity(self, pose: Pose2, time: float) -> NDArray[np.float64]:
        """Robot-frame velocity (vx, vy, omega) from the last rendered pose (zero if none)."""
        if self._last_pose is None:
            return np.zeros(3)
        p0, t0 = self._last_pose
        dt = time - t0
        if not 0 < dt <= 0.5:
            return np.zeros(3)
        d_world = np.array([pose.x - p0.x, pose.y - p0.y]) / dt
        c, s_ = np.cos(pose.theta), np.sin(pose.theta)
        omega = ((pose.theta - p0.theta + np.pi) % (2 * np.pi) - np.pi) / dt
        return np.array([c * d_world[0] + s_ * d_world[1], -s_ * d_world[0] + c * d_world[1], omega])

    def render(self, pose: Pose2, time: float = 0.0, rng: np.random.Generator | None = None,
               velocity_robot: NDArray[np.float64] | None = None) -> Frame:
        """Render the frame seen from ``pose`` (world) at ``time`` s. ``velocity_robot`` (vx, vy
        m/s, omega rad/s) drives the motion blur (default: from the last two rendered poses)."""
        self.check_pose(pose)
        rng = self._rng if rng is None else rng
        mid = None
        if not self._realistic:
            image = degrade(self._codes(pose, coloured=True), self.options, self._gain, rng)
            labels = functools.partial(self.labels, pose)
        else:
            image, labels, mid = self._render_realistic(pose, time, rng, velocity_robot)
        self._last_pose = (pose, float(time))
        truth = functools.partial(exact_ranges, self.layout, pose, self.angles, self.max_range)
        return Frame(image, labels, pose, truth, self.angles.copy(), float(time), mid)

    @staticmethod
    def _exposure_pose(pose: Pose2, v: NDArray[np.float64], t: float) -> Pose2:
        """The pose ``t`` s from ``pose`` (t < 0: earlier in the exposure) at the robot-frame
        velocity ``v`` (vx, vy, omega): straight in the world along the heading of ``pose``, the
        heading turning at omega. (Written out, not ``Pose2.vector_to_world``: its matrix product
        rounds differently in the last bit, and the rendered frames stay as they were.)"""
        c, s_ = np.cos(pose.theta), np.sin(pose.theta)
        dx, dy = v[0] * t, v[1] * t
        return Pose2(pose.x + c * dx - s_ * dy, pose.y + s_ * dx + c * dy, pose.theta + v[2] * t)

    def _render_realistic(self, pose: Pose2, time: float, rng: np.random.Generator,
                          velocity_robot: NDArray[np.float64] | None
                          ) -> tuple[NDArray[np.uint8], NDArray[np.uint8], Pose2 | None]:
        """(image, labels, the pose at the middle of the exposure, None when the frame is sharp)."""
        o = self.options
        image, codes = self._world_colours(pose)
        labels = cv2.LUT(codes, self._label_lut)
        mid = None
        if o.motion_blur > 0 and o.motion_samples > 1:
            v = self._previous_velocity(pose, time) if velocity_robot is None else np.asarray(velocity_robot, float)
            if np.any(v != 0):
                for k in range(1, o.motion_samples):  # the running mean of samples evenly spread over the exposure
                    sub = self._exposure_pose(pose, v, -o.motion_blur * k / (o.motion_samples - 1))
                    image = cv2.addWeighted(image, k / (k + 1), self._world_colours(sub)[0], 1 / (k + 1), 0.0)
                mid = self._exposure_pose(pose, v, -o.motion_blur / 2)  # their mean pose
                if self.robot is not None:  # the robot's own parts move with the camera: sharp
                    sharp = self.robot.mask
                    image[sharp] = cv2.applyColorMap(self.robot.codes, self._colour_lut)[sharp]
        if self._static_gain is not None:
            image = cv2.multiply(image, self._static_gain, scale=1.0 / GAIN_ONE)
        if o.auto_exposure > 0:
            mean = float(np.mean(cv2.mean(image, mask=self._disc)[:3]))
            gain = float(np.clip((o.exposure_target / max(mean, 1.0)) ** o.auto_exposure, 0.5, 2.0))
            image = cv2.convertScaleAbs(image, alpha=gain)
        img8 = degrade(image, RenderOptions(noise_std=o.noise_std, blur_sigma=o.blur_sigma), None, rng)
        if o.jpeg_quality > 0:
            ok, buf = cv2.imencode(".jpg", img8, [cv2.IMWRITE_JPEG_QUALITY, int(o.jpeg_quality)])
            img8 = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        return img8, labels, mid


def render_frame(layout: Layout, pose: Pose2, cal: Calibration | None = None,
                 options: RenderOptions = RenderOptions()) -> Frame:
    """One frame of ``layout`` seen from ``pose`` (the default calibration when ``cal`` is None).

    Builds an :class:`OmniCamera` each call: use the class to render many frames."""
    return OmniCamera(load_calibration() if cal is None else cal, layout, options).render(pose)


def render_marker_scene(cal: Calibration, markers_robot: NDArray[np.float64], marker_radius: float = 0.03,
                        options: RenderOptions = RenderOptions(), supersample: int = 4) -> Frame:
    """The calibration scene: an empty carpet with small magenta floor discs of
    ``marker_radius`` m centred at ``markers_robot`` (M, 2) (robot frame, m).

    Pixels near a disc edge are supersampled ``supersample`` x ``supersample`` times; their colour
    is the covered fraction's blend and their label MARKER when at least half is covered. The
    frame's pose is the origin; ranges are ``inf`` (nothing on the carpet).
    """
    markers = np.asarray(markers_robot, dtype=float)
    if markers.ndim != 2 or markers.shape[1] != 2:
        raise ValueError(f"markers_robot must have shape (M, 2), got {markers.shape}")
    if not np.isfinite(markers).all():
        raise ValueError("markers_robot contains NaN or inf")
    if not (np.isfinite(marker_radius) and marker_radius > 0):
        raise ValueError(f"marker_radius must be a positive number of m, got {marker_radius}")
    if not isinstance(supersample, int) or supersample < 1:
        raise ValueError(f"supersample must be a positive integer, got {supersample!r}")
    geo = camera_geometry(cal)
    h, w = cal.shape
    codes = geo.base_codes.copy()
    ann = np.sort(geo.flat_index)
    fx, fy = geo.floor_x.ravel()[ann], geo.floor_y.ravel()[ann]
    floor = np.hypot(fx, fy) > 0
    codes.reshape(-1)[ann] = np.where(floor, M_CARPET, M_BACKGROUND)
    colour_lut, label_lut = material_tables()
    coverage = np.zeros(h * w, dtype=float)
    if len(markers):
        from scipy.spatial import cKDTree

        tree = cKDTree(markers)
        # Candidates: floor pixels whose centre lies within the disc plus about two pixels'
        # footprint (floor resolution grows with distance: d(dist)/d(radius) from the model).
        dist = np.hypot(fx, fy)
        r_px = cal.radius_for_floor_distance(dist)
        px_m = np.minimum(1e-3 / np.maximum(cal.radius_for_floor_distance(dist + 1e-3) - r_px, 1e-9), 0.5)
        near, _ = tree.query(np.column_stack([fx, fy]))
        cand = floor & (near <= marker_radius + 2.0 * px_m + 0.005)
        flat = ann[cand]
        u, v = (flat % w).astype(float), (flat // w).astype(float)
        n = supersample
        off = (np.arange(n) + 0.5) / n - 0.5
        ou, ov = np.meshgrid(off, off)
        uv = np.column_stack([(u[:, None] + ou.ravel()).ravel(), (v[:, None] + ov.ravel()).ravel()])
        pts = cal.pixel_to_floor(uv)
        ok = np.isfinite(pts).all(axis=1)
        d = np.full(len(uv), np.inf)
        d[ok], _ = tree.query(pts[ok])
        coverage[flat] = (d <= marker_radius).reshape(-1, n * n).mean(axis=1)
    covered = coverage.reshape(h, w)
    codes = np.where(covered >= 0.5, np.uint8(M_MARKER), codes)
    base = cv2.LUT(cv2.merge([codes, codes, codes]), colour_lut).astype(np.float32)
    blend = covered[..., None] > 0
    carpet = np.asarray(PALETTE.carpet[::-1], dtype=np.float32)
    magenta = np.asarray(MARKER_RGB[::-1], dtype=np.float32)
    mixed = (1 - covered[..., None]) * carpet + covered[..., None] * magenta
    image = np.clip(np.rint(np.where(blend, mixed, base)), 0, 255).astype(np.uint8)
    labels = cv2.LUT(codes, label_lut)
    seq_light, seq_noise = np.random.SeedSequence(options.seed).spawn(2)
    gain = (lighting_gain(cal.shape, options.lighting, np.random.default_rng(seq_light),
                          (cal.cx, cal.cy), cal.outer_radius_px) if options.lighting > 0 else None)
    image = degrade(image, options, gain, np.random.default_rng(seq_noise))
    angles = line_angles()
    inf = np.full(angles.shape, np.inf)
    return Frame(image, labels, Pose2(), (inf, inf.copy()), angles, 0.0)
