"""The vision stage: masks, the BFS noise filter and scan lines (paper section 2.1 and Fig. 17).

One call per frame, :func:`process_frame` (or :meth:`Vision.process`, which holds the
per-calibration tables), turns a BGR omni image into a :class:`~omnilab.scan.Scan`:

1. **Masks.** Colours are judged in HSV ("the HSV color model is more resistant to shadows
   or light" than RGB). Obstacles are black: V at most ``v_max`` (and, optionally, S at most
   ``s_max``), the paper's form. The team's variant, ``obstacle_method="adaptive_grey"``,
   thresholds the mean of B, G, R instead, at a level that adapts to the light (see
   :func:`obstacle_mask_grey`). The red boundary lines are a hue band that wraps through 0
   degrees; the blue and yellow goals are hue bands too (where a goal stands: :mod:`omnilab.vision.goal`). Only the calibration's annulus
   (``inner_radius_px <= r <= outer_radius_px``) is searched: the robot body inside and the
   dark region outside the mirror rim are painted out. The black level follows the light
   (``exposure``, :func:`black_level` gives each frame's rule): by default ("levels", with a
   self-mask) it lies between the black of the robot's own body and the floor's level measured in
   each frame (per sector of image angle with ``exposure_sectors``), as far as ``v_max`` lies
   between ``black_reference`` and ``floor_reference``; without a self-mask it is ``v_max``, the
   paper's fixed level ("fixed"); "floor" and "radial" scale ``v_max`` by the floor's brightness.
2. **BFS noise filter** (:mod:`omnilab.vision.bfs`): 8-connected blobs seeded inside
   ``seed_radius_px``; blobs of ``min_blob_px`` pixels or fewer are noise.
3. **Scan lines.** ``n_lines`` radial lines (index 0 at the robot's front, counter-clockwise,
   angles :func:`omnilab.scan.line_angles`), from the inner radius outwards, each stopping
   at its first obstacle pixel; the floor distance of that point is the line's range. Lines end
   at the outer radius, or nearer, at the image radius of ``max_range`` (a pixel beyond it
   could only give a range beyond ``max_range``, i.e. inf). The boundary scan does the same on
   the red mask; with ``boundary_max_width`` > 0 only a red run that looks like a line on the floor
   counts (at most that deep in floor distance, not followed by black: a robot's red bumper rises
   from the floor and has the robot behind it; :func:`omnilab.vision.kernels.boundary_pass`). ``min_hit_run`` > 1 (not the default) asks for that many obstacle pixels in a
   row, which ignores one-pixel slivers of a box corner beside a line.

Sub-pixel range. Each line is sampled finely (``sample_step_px``) along the image of the floor
ray at its azimuth (through :meth:`Calibration.floor_to_pixel`, so tilt is honoured);
consecutive samples in the same pixel are merged, so a line is the ordered list of the pixels
it crosses. A line's range is the floor distance where it *enters* its first obstacle pixel,
the midpoint between the last sample of the previous pixel and the first sample of the
obstacle pixel: the boundary between the last floor pixel and the first obstacle pixel, which
is where the true floor edge lies on average (a pixel shows obstacle when its centre does).
The distances are computed once per (calibration, line count) from the mirror model; per frame,
each line's precomputed pixel indices are walked to its first hit.

Sub-pixel edges (``edge_level`` > 0, off by default; 0.4 for the realistic camera preset). A
fixed black level is met where a blurred edge has fallen most of the way from the floor to the
box, and where exactly depends on the local brightness (a lit box face near the black level, a
dim corner) and on the blur (lens, motion, JPEG). :func:`refine_edges` moves each directly seen
hit to where V along the line's own pixels crosses ``edge_level`` of the way from the local black
level to the local floor level, interpolated between pixel centres; it reads V = max(B, G, R) only at
the few line pixels around each hit (compiled, :func:`omnilab.vision.kernels.edge_pass`) and runs
after the first hit is found, before the mount estimates (which then use the refined neighbours).

The robot's own pixels (a calibration with a self-mask). Each line starts where the body ends
along it and skips the mount's pixels (:class:`VisionGeometry`). A strut or the rod crossing a
box's image would cut its blob in two, and the near piece alone may be too small for the noise
filter: a mount at most ``bridge_px`` wide with black on both sides joins the two pieces
(:func:`mount_bridges`). A hit right after a hidden stretch is known only to lie between where
the stretch began and where the obstacle is seen; with ``behind_mount="neighbours"`` (default)
the edge is taken from the nearest lines to either side that see it directly (a box's edge is
continuous across a thin strut, :func:`mount_estimates`), and a line with no such neighbour is
reported where the stretch began (``"nearest"``, the nearest it can be). A hit on a line's first
pixel past the body is reported at ``body_range``; the pipeline's blind-zone memory
(``blind_memory``, :class:`omnilab.scan.BlindMemory`) can replace that guess with what was seen
a moment before.

Per frame, only what the scans need is computed. Everything per calibration (annulus bounding
box, seed region, scan-line index arrays, mount bridges) is computed once and cached
(:func:`vision_geometry`). The default ``filter="fast"`` then reads only the scan-line pixels and
the blobs they touch, in compiled code (:mod:`omnilab.vision.kernels`): each line's pixels are
judged where they are read, and a black pixel that may carry a hit is the start of the paper's
breadth-first search, stopped as soon as its blob is known to have more than ``min_blob_px``
pixels; searched pixels are remembered, so each blob is searched once. The keep decision is that
of labelling every blob of the annulus, so the scans are identical (tested against
``filter="label"``, OpenCV's labelling of the whole annulus, the readable form, and against the
literal BFS, ``filter="literal"``). The whole-image masks (obstacles, kept and removed blobs, the
red and goal colours) are computed on first use by the same rules from the frame's copy kept in
the result (:class:`VisionResult`).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from omnilab.camera.model import Calibration
from omnilab.params import Params, ParamsError, check_positive, check_range
from omnilab.scan import Scan, shared_line_angles
from omnilab.vision.bfs import BlobFilter, filter_blobs_fast, filter_blobs_literal
from omnilab.vision.health import HealthCheck, HealthParams, check_counts, contrast_of
from omnilab.vision.kernels import (
    RULE_MASK,
    RULE_VALUE,
    RULE_VALUE_SAT,
    body_black,
    boundary_pass,
    edge_pass,
    first_ranges,
    floor_level,
    levels_pass,
    line_pass,
    mount_pass,
    obstacle_pass,
    scan_pass,
)

# per-frame timings: "hsv" the frame's copy and the scan-line pixels' colours (HSV, health counts,
# floor brightness, first red pixels), "masks" the health verdict and the frame's obstacle rule,
# "boundary" the boundary scan, "blobs" the obstacle hits (thresholding and noise filter), "scan"
# the ranges; the whole-image masks are lazy
STAGES = ("hsv", "masks", "blobs", "scan", "boundary")
NO_FRINGE = np.full((2, 1, 1), -1, dtype=np.int64)  # the line search's fringe table when the check is off
NO_BODY = np.zeros(0, dtype=np.intp)  # the line pass's body samples when the black level needs none
NO_BODY.setflags(write=False)
NO_FRINGE.setflags(write=False)


@dataclass(frozen=True)
class VisionParams(Params):
    """Thresholds and scan-line settings of the vision stage.

    Colour levels are OpenCV's 8-bit HSV: S and V in 0..255; hue is given in degrees of the hue
    circle (0..360; a band with ``lo > hi`` wraps through 0, as red does).
    """

    obstacle_method: Literal["hsv", "adaptive_grey"] = "hsv"  # paper's HSV or team's grey level
    obstacle_class: Literal["black", "not_floor"] = "black"  # obstacles: black (the paper's), or whatever is not carpet, line, ball or boundary (the calibration's learned colours)
    ball_hue_lo: float = 10.0  # deg, "not_floor": the ball's hue band (orange) ...
    ball_hue_hi: float = 45.0  # deg
    ball_s_min: int = 120  # 0-255, ... and its minimum saturation
    v_max: int = 70  # grey level 0-255: black obstacle when V <= v_max
    s_max: int = 255  # 0-255: and S <= s_max (255: saturation not used)
    grey_level: int = 45  # grey level 0-255, adaptive_grey: first cut on mean(B, G, R) (carpet ~74)
    grey_offset: float = 15.0  # grey levels, adaptive_grey: threshold = mean below grey_level + offset
    red_hue_lo: float = 340.0  # deg, red boundary hue band start (wraps through 0)
    red_hue_hi: float = 20.0  # deg, red band end
    red_s_min: int = 100  # 0-255, minimum saturation of red
    red_v_min: int = 80  # 0-255, minimum value of red
    blue_hue_lo: float = 200.0  # deg, blue goal hue band
    blue_hue_hi: float = 250.0  # deg
    yellow_hue_lo: float = 35.0  # deg, yellow goal hue band
    yellow_hue_hi: float = 70.0  # deg
    goal_s_min: int = 100  # 0-255, minimum saturation of goal colours
    goal_v_min: int = 80  # 0-255, minimum value of goal colours
    min_blob_px: int = 500  # px, blobs of this many pixels or fewer are noise (team: 500)
    seed_radius_px: float = 0.0  # px, BFS seeds only within this image radius; 0 = outer radius
    n_lines: int = 120  # scan lines (team: 120, 3 deg apart)
    max_range: float = 4.0  # m, farthest range reported; beyond is inf
    sample_step_px: float = 0.25  # px, sampling step along a scan line (sub-pixel)
    min_hit_run: int = 1  # px, a hit needs this many obstacle pixels in a row (1 = the paper's first pixel)
    filter: Literal["fast", "label", "literal"] = "fast"  # noise filter: compiled line search | labelling of the whole ROI | the paper's queue (same result)
    mask_margin_px: int = 2  # px, the calibration's self-mask is grown by this much (blur, JPEG fringes)
    max_start_range: float = 0.8  # m, a line whose body ends farther out than this is unusable
    min_free_fraction: float = 0.5  # 0-1, a line with less of its pixels free of the robot is unusable
    max_blind_gap_deg: float = 15.0  # deg, unusable lines side by side spanning more: frame flagged
    exposure: Literal["fixed", "floor", "radial", "levels"] = "levels"  # black level: fixed, or scaled by the floor's brightness (whole frame, or per ring of radius), or between the body's black and the floor's level per sector ("levels": fixed without a self-mask)
    floor_reference: float = 125.0  # grey level, floor brightness v_max is meant for ("floor", "radial", "levels" exposure)
    floor_percentile: float = 75.0  # %, the frame's floor brightness: this percentile of V on the free lines
    exposure_scale_min: float = 0.8  # 1, the black level is scaled by at least this ...
    exposure_scale_max: float = 1.5  # 1, ... and at most this (a box filling a ring cannot drop it to nothing)
    exposure_rings: int = 10  # rings of equal width in radius, "radial" exposure
    exposure_sectors: int = 1  # sectors of equal width in image angle, "levels" exposure (uneven light: a lamp on one side)
    black_reference: float = 25.0  # grey level, "levels": the body's black level v_max is meant for (with floor_reference)
    black_percentile: float = 10.0  # %, "levels": the frame's black level, this percentile of V on the self-mask's inner pixels
    stop_at_boundary: bool = False  # ignore obstacles beyond a line's first red boundary hit (field's end)
    boundary_max_width: float = 0.0  # m, a red run along a line is the boundary only if at most this deep in floor distance and not followed by black (a bumper is not); 0 = any red pixel (the paper's)
    behind_mount: Literal["nearest", "seen", "neighbours"] = "neighbours"  # a hit just past the mount: where it hides from, as seen, or from the neighbouring lines' edge (else nearest)
    bridge_px: int = 12  # px, a mount at most this wide between two black pieces joins them for the noise filter (0 = never)
    neighbour_lines: int = 2  # lines, "neighbours": look this many lines to each side for a seen edge
    neighbour_tolerance: float = 0.1  # 1, "neighbours": a neighbour's edge may lie this fraction outside the hidden stretch
    body_range: float = 0.22  # m, the robot's own reach: a hit where the body's image ends is reported here
    blind_memory: float = 0.0  # s, how long obstacles seen near the robot are remembered for its blind zone (0 = off; omnilab.scan.BlindMemory)
    blind_memory_reach: float = 1.0  # m, hits within this range are remembered
    edge_level: float = 0.0  # 0-0.9, sub-pixel edge (refine_edges): the hit moves to where V along the line crosses this fraction of the way from the local black level up to the local floor level; 0 = off (the first obstacle pixel's entry, the paper's)
    edge_window_px: int = 3  # px, refine_edges: the crossing is looked for this many pixels before the first obstacle pixel
    fringe_check: bool = False  # a hit pixel beside the mount along a line counts only if the obstacle goes on across it (drop_mount_fringe)
    health: HealthParams = field(default_factory=HealthParams)  # frame health checks (too dark, washed out, uniform)

    def __post_init__(self) -> None:
        if self.obstacle_method not in ("hsv", "adaptive_grey"):
            raise ParamsError(f"obstacle_method must be 'hsv' or 'adaptive_grey', got {self.obstacle_method!r}")
        if self.obstacle_class not in ("black", "not_floor"):
            raise ParamsError(f"obstacle_class must be 'black' or 'not_floor', got {self.obstacle_class!r}")
        check_range("ball_hue_lo", self.ball_hue_lo, 0.0, 360.0)
        check_range("ball_hue_hi", self.ball_hue_hi, 0.0, 360.0)
        if isinstance(self.ball_s_min, bool) or not isinstance(self.ball_s_min, int):
            raise ParamsError(f"ball_s_min must be an integer grey level, got {self.ball_s_min!r}")
        check_range("ball_s_min", self.ball_s_min, 0, 255)
        if self.filter not in ("fast", "label", "literal"):
            raise ParamsError(f"filter must be 'fast', 'label' or 'literal', got {self.filter!r}")
        for name in ("v_max", "s_max", "grey_level", "red_s_min", "red_v_min", "goal_s_min", "goal_v_min"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise ParamsError(f"{name} must be an integer grey level, got {v!r}")
            check_range(name, v, 0, 255)
        check_range("grey_offset", self.grey_offset, -255.0, 255.0)
        for name in ("red_hue_lo", "red_hue_hi", "blue_hue_lo", "blue_hue_hi", "yellow_hue_lo", "yellow_hue_hi"):
            check_range(name, getattr(self, name), 0.0, 360.0)
        if isinstance(self.min_blob_px, bool) or not isinstance(self.min_blob_px, int) or self.min_blob_px < 0:
            raise ParamsError(f"min_blob_px must be a non-negative integer, got {self.min_blob_px!r}")
        check_range("seed_radius_px", self.seed_radius_px, 0.0, 1e5)
        if isinstance(self.n_lines, bool) or not isinstance(self.n_lines, int) or not 4 <= self.n_lines <= 3600:
            raise ParamsError(f"n_lines must be an integer in [4, 3600], got {self.n_lines!r}")
        check_positive("max_range", self.max_range)
        check_range("sample_step_px", self.sample_step_px, 0.01, 1.0)
        if isinstance(self.min_hit_run, bool) or not isinstance(self.min_hit_run, int) or not 1 <= self.min_hit_run <= 20:
            raise ParamsError(f"min_hit_run must be an integer in [1, 20], got {self.min_hit_run!r}")
        if isinstance(self.mask_margin_px, bool) or not isinstance(self.mask_margin_px, int) or not 0 <= self.mask_margin_px <= 20:
            raise ParamsError(f"mask_margin_px must be an integer in [0, 20], got {self.mask_margin_px!r}")
        check_positive("max_start_range", self.max_start_range)
        check_range("min_free_fraction", self.min_free_fraction, 0.0, 1.0)
        check_range("max_blind_gap_deg", self.max_blind_gap_deg, 0.0, 360.0)
        if self.exposure not in ("fixed", "floor", "radial", "levels"):
            raise ParamsError(f"exposure must be 'fixed', 'floor', 'radial' or 'levels', got {self.exposure!r}")
        if isinstance(self.exposure_sectors, bool) or not isinstance(self.exposure_sectors, int) or not 1 <= self.exposure_sectors <= 16:
            raise ParamsError(f"exposure_sectors must be an integer in [1, 16], got {self.exposure_sectors!r}")
        check_range("black_reference", self.black_reference, 0.0, 254.0)
        check_range("black_percentile", self.black_percentile, 0.0, 100.0)
        check_range("exposure_scale_min", self.exposure_scale_min, 0.1, 1.0)
        check_range("exposure_scale_max", self.exposure_scale_max, 1.0, 4.0)
        if isinstance(self.exposure_rings, bool) or not isinstance(self.exposure_rings, int) or not 1 <= self.exposure_rings <= 64:
            raise ParamsError(f"exposure_rings must be an integer in [1, 64], got {self.exposure_rings!r}")
        check_range("floor_reference", self.floor_reference, 1.0, 255.0)
        check_range("floor_percentile", self.floor_percentile, 1.0, 99.0)
        if self.black_reference >= self.floor_reference:
            raise ParamsError(f"black_reference ({self.black_reference}) must be below floor_reference ({self.floor_reference})")
        check_positive("body_range", self.body_range)
        check_range("blind_memory", self.blind_memory, 0.0, 60.0)
        check_positive("blind_memory_reach", self.blind_memory_reach)
        check_range("edge_level", self.edge_level, 0.0, 0.9)
        if isinstance(self.edge_window_px, bool) or not isinstance(self.edge_window_px, int) or not 1 <= self.edge_window_px <= 8:
            raise ParamsError(f"edge_window_px must be an integer in [1, 8], got {self.edge_window_px!r}")
        if self.behind_mount not in ("nearest", "seen", "neighbours"):
            raise ParamsError(f"behind_mount must be 'nearest', 'seen' or 'neighbours', got {self.behind_mount!r}")
        if isinstance(self.neighbour_lines, bool) or not isinstance(self.neighbour_lines, int) or not 1 <= self.neighbour_lines <= 10:
            raise ParamsError(f"neighbour_lines must be an integer in [1, 10], got {self.neighbour_lines!r}")
        check_range("neighbour_tolerance", self.neighbour_tolerance, 0.0, 1.0)
        if isinstance(self.bridge_px, bool) or not isinstance(self.bridge_px, int) or not 0 <= self.bridge_px <= 40:
            raise ParamsError(f"bridge_px must be an integer in [0, 40], got {self.bridge_px!r}")
        if not isinstance(self.fringe_check, bool):
            raise ParamsError(f"fringe_check must be true or false, got {self.fringe_check!r}")
        check_range("boundary_max_width", self.boundary_max_width, 0.0, 10.0)
        if not isinstance(self.stop_at_boundary, bool):
            raise ParamsError(f"stop_at_boundary must be true or false, got {self.stop_at_boundary!r}")
        if not isinstance(self.health, HealthParams):
            raise ParamsError(f"health must be HealthParams, got {type(self.health).__name__}")


# -- masks --------------------------------------------------------------------------------------
# OpenCV's BGR2HSV_FULL gives hue in 0..255 for 0..360 degrees, so hue arithmetic in uint8 is
# exactly modulo the hue circle: a band is tested by rotating hue so that the band starts at 0.

HUE_CODES = 256  # hue codes per turn of the hue circle (COLOR_BGR2HSV_FULL)


def to_hsv(image_bgr: NDArray[np.uint8]) -> tuple[NDArray[np.uint8], NDArray[np.uint8], NDArray[np.uint8]]:
    """(H, S, V) planes (each (h, w) uint8) of a BGR image; hue in codes of 360/256 degrees."""
    h, s, v = cv2.split(cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV_FULL))
    return h, s, v


def hue_codes(lo_deg: float, hi_deg: float) -> tuple[int, int]:
    """(start code, width in codes) of the hue band [lo_deg, hi_deg] (wrapping through 0 when
    lo_deg > hi_deg): a hue code c is in the band when (c - start) mod 256 <= width."""
    lo = int(math.ceil(lo_deg * HUE_CODES / 360.0 - 1e-9))
    hi = int(math.floor(hi_deg * HUE_CODES / 360.0 + 1e-9))
    if lo_deg > hi_deg:
        hi += HUE_CODES
    width = hi - lo
    if width >= HUE_CODES - 1:
        return 0, HUE_CODES - 1
    return lo % HUE_CODES, max(width, -1)


def hue_band(h: NDArray[np.uint8], lo_deg: float, hi_deg: float) -> NDArray[np.uint8]:
    """(h, w) uint8 1/0: hue plane ``h`` (codes, :func:`to_hsv`) inside [lo_deg, hi_deg]."""
    start, width = hue_codes(lo_deg, hi_deg)
    if width < 0:
        return np.zeros_like(h)
    rotated = h if start == 0 else np.subtract(h, np.uint8(start))  # uint8: wraps mod 256
    return cv2.threshold(rotated, width, 1, cv2.THRESH_BINARY_INV)[1]


def at_least(plane: NDArray[np.uint8], level: int) -> NDArray[np.uint8]:
    """(h, w) uint8 1/0: plane >= level."""
    if level <= 0:
        return np.ones_like(plane)
    return cv2.threshold(plane, level - 1, 1, cv2.THRESH_BINARY)[1]


def at_most(plane: NDArray[np.uint8], level: int) -> NDArray[np.uint8]:
    """(h, w) uint8 1/0: plane <= level."""
    return cv2.threshold(plane, level, 1, cv2.THRESH_BINARY_INV)[1]


def colour_mask(h: NDArray[np.uint8], s: NDArray[np.uint8], v: NDArray[np.uint8], lo_deg: float,
                hi_deg: float, s_min: int, v_min: int) -> NDArray[np.uint8]:
    """(h, w) uint8 1/0: hue in [lo_deg, hi_deg] (wrapping), S >= s_min and V >= v_min."""
    return cv2.bitwise_and(hue_band(h, lo_deg, hi_deg), cv2.bitwise_and(at_least(s, s_min), at_least(v, v_min)))


def obstacle_mask_hsv(s: NDArray[np.uint8], v: NDArray[np.uint8], v_max: int, s_max: int = 255) -> NDArray[np.uint8]:
    """(h, w) uint8 1/0: black pixels, V <= v_max and S <= s_max (the paper's HSV form)."""
    black = at_most(v, v_max)
    return black if s_max >= 255 else cv2.bitwise_and(black, at_most(s, s_max))


def value_at_most(image_bgr: NDArray[np.uint8], level: int, region: NDArray[np.uint8] | None = None
                  ) -> NDArray[np.uint8]:
    """(h, w) uint8 1/0: HSV's V = max(B, G, R) <= level (and inside ``region``, 1/0, when
    given), without the HSV conversion.

    Every channel above ``level`` becomes 255 (one threshold over all channels); packing that
    0/255 image into 16-bit BGR565 keeps some bits of every 255 channel, so a pixel packs to 0
    exactly when none of its channels was above.
    """
    above = cv2.threshold(image_bgr, level, 255, cv2.THRESH_BINARY)[1]
    packed = cv2.cvtColor(above, cv2.COLOR_BGR2BGR565).view(np.uint16)[..., 0]  # (h, w)
    below = cv2.compare(packed, 0, cv2.CMP_EQ)  # 255/0
    return cv2.min(below, region) if region is not None else at_least(below, 1)


def grey_mean(image_bgr: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """(H, W) uint8: the team's grey level, the mean of B, G and R (rounded)."""
    return cv2.transform(image_bgr, np.full((1, 3), 1.0 / 3.0))


def obstacle_mask_grey(
    image_bgr: NDArray[np.uint8], level: int, offset: float, region: NDArray[np.uint8] | None = None
) -> tuple[NDArray[np.uint8], float]:
    """The team's adaptive grey-level threshold: ((H, W) uint8 1/0 mask, threshold).

    The grey level g = mean(B, G, R). The pixels (inside ``region``, 1/0, when given) with
    g < ``level`` are "already below"; the threshold is their mean grey level shifted by
    ``offset``: t = mean(g | g < level) + offset, so it follows the light (dimmer light, darker
    obstacles, lower threshold). Black: g < t. With nothing below ``level``, t = ``level``.
    This is this project's reading of the team's rule (docs/field-and-camera.md); the paper uses HSV.
    """
    g = grey_mean(image_bgr)
    below = at_most(g, level - 1) if level > 0 else np.zeros_like(g)
    if region is not None:
        below = cv2.bitwise_and(below, region)
    n_below = cv2.countNonZero(below)
    t = float(cv2.mean(g, mask=below)[0]) + offset if n_below else float(level)
    t = min(max(t, 0.0), 256.0)
    mask = at_most(g, int(math.ceil(t)) - 1) if t >= 1 else np.zeros_like(g)
    return mask, t


# -- per-calibration geometry -------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ScanLines:
    """Precomputed scan lines of one calibration, in the region of interest (ROI) coordinates.

    ``index`` (N, S) intp: flat indices into the ROI of the pixels each line crosses, in order
    from the inner radius outwards, padded with ``pad_index`` (a pixel never in the annulus).
    ``distance`` (N, S) m: floor distance where the line enters that pixel (inf above the
    horizon and for padding). ``entry_px`` (N, S, 2) (u, v) full-image px of that entry point.
    ``angles`` (N,) rad, robot frame. ``polylines`` (N, 2, 2) px: start and end of each line.
    """

    angles: NDArray[np.float64]
    index: NDArray[np.intp]
    distance: NDArray[np.float64]
    entry_px: NDArray[np.float64]
    count: NDArray[np.int64]
    pad_index: int
    polylines: NDArray[np.float64]

    @property
    def n(self) -> int:
        return int(self.angles.shape[0])


@dataclass(frozen=True, eq=False)
class VisionGeometry:
    """Everything the per-frame path needs from a calibration (and its self-mask), computed once.

    The searched region ``annulus`` is the annulus minus the robot's own pixels (the
    calibration's self-mask grown by ``mask_margin_px``). Along each scan line, ``line_start``
    is the first pixel past the robot's body (the end of the run of robot pixels the line
    starts in): a line starts where the body ends along it. ``line_free`` marks the pixels a
    hit may be found on (past the start, in the region: mount pixels further out are skipped,
    the line carries on past a strut). ``hidden_distance`` is the distance a hit just past a
    strut or the rod is reported at: where the hidden stretch began (the obstacle may start
    anywhere under the mount; the nearest possible is reported); a hit on a line's very first
    pixel past the body is reported at ``body_range``: the obstacle may reach in under the
    body's image (with a self-mask only). A line is ``line_usable`` when
    its body ends within ``max_start_range`` and at least ``min_free_fraction`` of its pixels
    out to ``max_range`` are free; ``coverage_problem`` is non-empty when unusable lines side by
    side span more than ``max_blind_gap_deg`` (every frame is then flagged).
    """

    cal: Calibration
    roi: tuple[int, int, int, int]  # (row0, row1, col0, col1) bounding box of the annulus
    annulus: NDArray[np.uint8]  # (h, w) 1 in the searched region (annulus minus robot), 0 elsewhere (ROI)
    annulus255: NDArray[np.uint8]  # (h, w) 255/0 (ROI)
    annulus_px: int  # pixel count of the searched region
    seed_index: NDArray[np.intp] | None  # flat ROI indices of the seed region; None = all
    seed_mask: NDArray[np.bool_] | None  # (h, w) the same as a mask; None = all
    lines: ScanLines
    line_in_annulus: NDArray[np.bool_]  # (N, S) the searched region at each scan-line pixel (False for padding)
    line_map: NDArray[np.int16]  # (N, S, 2) (col, row) ROI px of each scan-line pixel (cv2.remap map)
    robot_roi: NDArray[np.uint8]  # (h, w) 1 on the robot's own pixels (grown mask or inner disc) (ROI)
    line_start: NDArray[np.int64]  # (N,) index along each line of its first pixel past the body
    start_radius_px: NDArray[np.float64]  # (N,) px, image radius where each line starts
    start_distance: NDArray[np.float64]  # (N,) m, floor distance there
    line_free: NDArray[np.bool_]  # (N, S) pixels a hit may be found on
    free_fraction: NDArray[np.float64]  # (N,) share of each line's pixels (to max_range) that are free
    line_usable: NDArray[np.bool_]  # (N,) the line has usable floor
    hidden_distance: NDArray[np.float64]  # (N, S) m, the range a hit at each pixel is reported at
    coverage_problem: str  # "" or why no frame of this camera can be driven on
    has_mask: bool  # the calibration carries a self-mask
    radius_roi: NDArray[np.float32]  # (h, w) px from the image centre (ROI)
    free_radius: NDArray[np.float32]  # (F,) px, radius of each free scan-line pixel (line_free order)
    bridges: tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]] | None = None  # mount_bridges (flat ROI indices); None: no mask

    @property
    def usable_count(self) -> int:
        return int(self.line_usable.sum())

    def crop(self, image: NDArray) -> NDArray:
        r0, r1, c0, c1 = self.roi
        return image[r0:r1, c0:c1]

    def on_lines(self, roi_image: NDArray) -> NDArray:
        """(N, S[, C]) the values of a ROI image at the scan-line pixels (``lines.index``).

        The same as ``np.take(roi_image.reshape(-1, C), lines.index, axis=0)``, but a
        nearest-neighbour ``cv2.remap`` on integer coordinates is an exact gather, and faster.
        """
        return cv2.remap(roi_image, self.line_map, None, cv2.INTER_NEAREST)

    def full(self, roi_mask: NDArray) -> NDArray[np.bool_]:
        """A (H, W) bool image from a ROI mask (zero outside the ROI)."""
        out = np.zeros(self.cal.shape, dtype=bool)
        r0, r1, c0, c1 = self.roi
        out[r0:r1, c0:c1] = roi_mask.astype(bool)
        return out


def _scan_lines(cal: Calibration, n_lines: int, step_px: float, roi: tuple[int, int, int, int],
                pad_index: int, max_range: float = np.inf) -> ScanLines:
    r0, r1, c0, c1 = roi
    w = c1 - c0
    angles = shared_line_angles(n_lines)  # read-only, shared: a Scan given it does not re-check it
    # Out to the outer radius; samples beyond the image radius of max_range (plus a margin for
    # tilt) could only give ranges beyond max_range, i.e. inf, so they are not read.
    r_end = cal.outer_radius_px
    if np.isfinite(max_range):
        r_end = min(r_end, float(cal.radius_for_floor_distance(max_range)) * (1 + 2 * max(abs(cal.tilt_x), abs(cal.tilt_y))) + 2.0)
    r = np.arange(cal.inner_radius_px, r_end + 1e-9, step_px)  # (K,) px
    d = np.asarray(cal.floor_distance(r), dtype=float)  # (K,) m, untilted parametrisation
    below = np.isfinite(d)
    k = r.shape[0]
    # Floor part: the image of the floor ray at each azimuth (tilt-aware); above the horizon:
    # straight on radially at the image angle of the azimuth.
    ca, sa = np.cos(angles)[:, None], np.sin(angles)[:, None]
    pts = np.full((n_lines, k, 2), np.nan)
    if below.any():
        db = d[below]
        xy = np.stack([ca * db, sa * db], axis=-1).reshape(-1, 2)
        pts[:, below] = cal.floor_to_pixel(xy).reshape(n_lines, -1, 2)
    psi = cal.image_angle(angles)[:, None]
    pts[:, ~below, 0] = cal.cx + r[~below] * np.cos(psi)
    pts[:, ~below, 1] = cal.cy + r[~below] * np.sin(psi)
    dist = np.broadcast_to(np.where(below, d, np.inf), (n_lines, k))
    col = np.floor(pts[..., 0] + 0.5).astype(np.int64) - c0
    row = np.floor(pts[..., 1] + 0.5).astype(np.int64) - r0
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < r1 - r0)
    flat = np.where(inside, row * w + col, pad_index)
    new = np.ones((n_lines, k), dtype=bool)
    new[:, 1:] = flat[:, 1:] != flat[:, :-1]
    new &= flat != pad_index
    counts = new.sum(axis=1)
    s = int(counts.max()) if counts.size else 0
    index = np.full((n_lines, s), pad_index, dtype=np.intp)
    distance = np.full((n_lines, s), np.inf)
    entry = np.full((n_lines, s, 2), np.nan)
    prev = np.concatenate([np.zeros((n_lines, 1), dtype=np.int64), np.arange(k - 1)[None].repeat(n_lines, 0)], axis=1)
    prev[:, 0] = 0
    # Entry point of a pixel: midway between its first sample and the sample before it.
    mid_d = 0.5 * (dist + np.take_along_axis(dist, prev, axis=1))
    mid_p = 0.5 * (pts + np.take_along_axis(pts, prev[..., None], axis=1))
    for i in range(n_lines):  # once per calibration, not per frame
        j = np.nonzero(new[i])[0]
        index[i, : j.size] = flat[i, j]
        distance[i, : j.size] = mid_d[i, j]
        entry[i, : j.size] = mid_p[i, j]
    ends = pts[:, [0, -1]]
    for a in (index, distance, entry, counts, ends):
        a.setflags(write=False)
    return ScanLines(angles, index, distance, entry, counts, pad_index, ends)


def check_floor_visible(cal: Calibration, max_range: float) -> None:
    """Raise ``ValueError`` when a calibration cannot see floor within ``max_range``: the image
    radius of ``max_range`` at or inside ``inner_radius_px`` (every floor point within range is
    hidden by the robot body)."""
    if not math.isfinite(max_range):
        return
    r = float(cal.radius_for_floor_distance(max_range))
    if r <= cal.inner_radius_px:
        raise ValueError(
            f"this calibration sees no floor within max_range {max_range:g} m: that range images at radius "
            f"{r:.1f} px, inside the robot body (inner_radius_px {cal.inner_radius_px}); check the "
            "calibration (f_px, mirror constants, focus_height) or lower inner_radius_px")


def _runs_longest_circular(flags: NDArray[np.bool_]) -> tuple[int, int]:
    """(length, start index) of the longest circular run of True in ``flags`` (N,)."""
    n = flags.shape[0]
    if flags.all():
        return n, 0
    if not flags.any():
        return 0, 0
    k = int(np.argmin(flags))  # a False: unroll the circle there
    rolled = np.roll(flags, -k)
    padded = np.concatenate([[False], rolled, [False]]).astype(np.int8)
    d = np.diff(padded)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    i = int(np.argmax(ends - starts))
    return int(ends[i] - starts[i]), int((starts[i] + k) % n)


def mount_bridges(robot: NDArray[np.bool_], region: NDArray[np.bool_], max_width_px: int
                  ) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """The robot's pixels that may bridge an obstacle across the mount: (index, side_a, side_b)
    flat indices into the (h, w) image.

    A strut or the rod crossing a box's image cuts its black blob in two, and the near piece
    alone may be too small for the noise filter (``min_blob_px``): the box's real near edge
    would be dropped. For every robot pixel within ``max_width_px`` of the robot's edge, the
    nearest pixel outside the robot (``side_a``) and the first pixel outside it straight on
    through the pixel (``side_b``, at most ``max_width_px`` from ``side_a``) are the two sides
    of the mount there. Per frame, a bridge pixel counts as black for the blob search when
    both its sides are black (:func:`process_frame`): a thin mount between two black pieces
    joins them, a mount beside one black piece joins nothing, and the body (wider than
    ``max_width_px``) never bridges. Only pixels whose sides both lie in the searched ``region``
    are kept."""
    h, w = robot.shape
    if not robot.any() or max_width_px <= 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty, empty
    inside = robot.astype(np.uint8)
    dist, lab = cv2.distanceTransformWithLabels(inside, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    zr, zc = np.nonzero(inside == 0)
    lab_r = np.zeros(int(lab.max()) + 1, dtype=np.int64)
    lab_c = np.zeros_like(lab_r)
    lab_r[lab[zr, zc]], lab_c[lab[zr, zc]] = zr, zc
    pr, pc = np.nonzero(robot & (dist <= max_width_px))
    ar, ac = lab_r[lab[pr, pc]], lab_c[lab[pr, pc]]
    ur, uc = (pr - ar).astype(float), (pc - ac).astype(float)
    norm = np.maximum(np.hypot(ur, uc), 1e-9)
    ur, uc = ur / norm, uc / norm
    br = np.full(pr.shape, -1, dtype=np.int64)
    bc = np.full(pr.shape, -1, dtype=np.int64)
    for t in range(1, 2 * max_width_px + 2):  # march on through the pixel to the far side
        qr = np.rint(pr + t * ur).astype(np.int64)
        qc = np.rint(pc + t * uc).astype(np.int64)
        ok = (qr >= 0) & (qr < h) & (qc >= 0) & (qc < w)
        out = np.zeros(pr.shape, dtype=bool)
        out[ok] = ~robot[qr[ok], qc[ok]]
        new = out & (br < 0)
        br[new], bc[new] = qr[new], qc[new]
    keep = (br >= 0)
    keep[keep] &= np.hypot(br[keep] - ar[keep], bc[keep] - ac[keep]) <= max_width_px + 1
    keep[keep] &= region[ar[keep], ac[keep]] & region[br[keep], bc[keep]]
    return ((pr * w + pc)[keep].astype(np.intp), (ar * w + ac)[keep].astype(np.intp),
            (br * w + bc)[keep].astype(np.intp))


@functools.lru_cache(maxsize=16)
def vision_geometry(cal: Calibration, n_lines: int = 120, sample_step_px: float = 0.25,
                    seed_radius_px: float = 0.0, max_range: float = np.inf, mask_margin_px: int = 2,
                    max_start_range: float = 0.8, min_free_fraction: float = 0.5,
                    max_blind_gap_deg: float = 15.0, body_range: float = 0.22, bridge_px: int = 12) -> VisionGeometry:
    """Per-calibration tables for the per-frame path (cached per calibration, mask included).

    Raises ``ValueError`` when the calibration cannot see floor within ``max_range``."""
    check_floor_visible(cal, max_range)
    h, w = cal.shape
    ro = cal.outer_radius_px
    r0, r1 = max(int(math.floor(cal.cy - ro)), 0), min(int(math.ceil(cal.cy + ro)) + 1, h)
    c0, c1 = max(int(math.floor(cal.cx - ro)), 0), min(int(math.ceil(cal.cx + ro)) + 1, w)
    v, u = np.mgrid[r0:r1, c0:c1]
    rad = np.hypot(u - cal.cx, v - cal.cy)
    ann = (rad >= cal.inner_radius_px) & (rad <= cal.outer_radius_px)
    robot = rad < cal.inner_radius_px
    if cal.self_mask is not None:
        m = cal.self_mask.array().astype(np.uint8)
        if mask_margin_px > 0:
            k = 2 * mask_margin_px + 1
            m = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
        robot = robot | m[r0:r1, c0:c1].astype(bool)
    region = ann & ~robot
    # The pixel nearest the image centre is inside the robot body: never in the region.
    pad_index = int(round(cal.cy) - r0) * (c1 - c0) + int(round(cal.cx) - c0)
    seed_r = seed_radius_px if seed_radius_px > 0 else ro
    if seed_r >= ro:
        seed_index, seed_mask = None, None
    else:
        seed_mask = region & (rad <= seed_r)
        seed_index = np.flatnonzero(seed_mask)
    lines = _scan_lines(cal, n_lines, sample_step_px, (r0, r1, c0, c1), pad_index, max_range)
    real = lines.index != pad_index  # (N, S) a pixel of the line (not padding)
    on_robot = robot.ravel()[lines.index] & real
    line_in_region = region.ravel()[lines.index] & real
    # Start: the end of the run of robot pixels each line begins in.
    s_idx = np.arange(lines.index.shape[1])
    not_robot = ~on_robot & real
    start = np.where(not_robot.any(axis=1), not_robot.argmax(axis=1), lines.count)
    past = s_idx[None, :] >= start[:, None]
    free = line_in_region & past
    rows = np.arange(lines.n)
    first = np.minimum(start, lines.index.shape[1] - 1)
    has_start = start < lines.count
    start_d = np.where(has_start, lines.distance[rows, first], np.inf)
    start_px = np.where(has_start[:, None], lines.entry_px[rows, first], np.nan)
    start_r = np.hypot(start_px[:, 0] - cal.cx, start_px[:, 1] - cal.cy)
    in_range = real & (lines.distance <= (max_range if math.isfinite(max_range) else np.inf))
    n_in = np.maximum(in_range.sum(axis=1), 1)
    free_frac = (free & in_range).sum(axis=1) / n_in
    usable = has_start & (start_d <= max_start_range) & (free_frac >= min_free_fraction)
    # A hit right after hidden pixels (mount, or outside the region) is reported where they began.
    hidden = ~line_in_region & past & real
    begin = np.where(hidden & ~np.concatenate([np.zeros((lines.n, 1), bool), hidden[:, :-1]], axis=1),
                     s_idx[None, :], -1)
    last_begin = np.maximum.accumulate(begin, axis=1)  # start of the latest hidden run at or before s
    prev_hidden = np.concatenate([np.zeros((lines.n, 1), bool), hidden[:, :-1]], axis=1)
    src = np.where(prev_hidden & (last_begin >= 0), np.roll(last_begin, 1, axis=1), s_idx[None, :])
    src = np.where(src < 0, s_idx[None, :], src)
    hidden_d = np.take_along_axis(lines.distance, src, axis=1)
    if cal.self_mask is not None:
        # An obstacle already there where the body's image ends may reach in under it, up to the
        # robot itself: reported at body_range (or the calibration's inner radius, if farther).
        near = max(body_range, float(cal.floor_distance(cal.inner_radius_px)))
        hidden_d[rows[has_start], first[has_start]] = np.minimum(hidden_d[rows[has_start], first[has_start]], near)
    blind, at = _runs_longest_circular(~usable)
    gap_deg = blind * 360.0 / lines.n
    problem = ""
    if gap_deg > max_blind_gap_deg:
        a0 = math.degrees(float(lines.angles[at]))
        problem = (f"self-mask leaves {blind} scan lines side by side without usable floor ({gap_deg:.0f} deg "
                   f"from azimuth {a0:.0f} deg, > max_blind_gap_deg {max_blind_gap_deg:g}); "
                   f"{int(usable.sum())} of {lines.n} lines usable: the robot cannot see around itself")
    annulus = region.astype(np.uint8)
    line_row, line_col = np.divmod(lines.index, c1 - c0)
    line_map = np.stack([line_col, line_row], axis=-1).astype(np.int16)
    robot_roi = robot.astype(np.uint8)
    radius_roi = rad.astype(np.float32)
    free_radius = radius_roi.ravel()[lines.index[free]]
    bridges = mount_bridges(robot & ann, region, bridge_px) if cal.self_mask is not None else None
    for a in (line_in_region, line_map, robot_roi, start, start_r, start_d, free, free_frac, usable, hidden_d,
              radius_roi, free_radius, annulus, *(bridges or ())):
        a.setflags(write=False)
    return VisionGeometry(cal, (r0, r1, c0, c1), annulus, annulus * np.uint8(255), int(region.sum()),
                          seed_index, seed_mask, lines, line_in_region, line_map, robot_roi, start,
                          start_r, start_d, free, free_frac, usable, hidden_d, problem,
                          cal.self_mask is not None, radius_roi, free_radius, bridges)


class RingTables(NamedTuple):
    """Zones of the image in which the black level is set: rings of equal width in image radius,
    from the lines' innermost to outermost free pixel ("radial" exposure), or sectors of equal
    width in image angle ("levels" exposure); one zone otherwise. Zone index = ring (rings) or
    sector (sectors)."""

    ring_roi: NDArray[np.uint8]  # (h, w) zone index of each ROI pixel
    zone_code: NDArray[np.uint8]  # (h * w,) 0 outside the searched region, else 1 + ring_roi (the line search's one table for both)
    ring_free: NDArray[np.intp]  # (F,) zone of each free scan-line pixel (line_free order)
    ring_line: NDArray[np.uint8]  # (N, S) zone of each scan-line pixel (0 where not free)
    r0: float  # px, inner radius of ring 0
    width: float  # px, ring width


@functools.lru_cache(maxsize=16)
def _ring_tables(geom: VisionGeometry, rings: int, sectors: int = 1) -> RingTables:
    """The :class:`RingTables` of a geometry (cached): ``rings`` rings, or with ``sectors`` > 1
    that many sectors (sector 0 starting at image angle -180 deg)."""
    fr = geom.free_radius
    lo, hi = (float(fr.min()), float(fr.max()) + 1e-6) if fr.size else (0.0, 1.0)
    width = (hi - lo) / rings
    if sectors > 1:
        r0, _, c0, _ = geom.roi
        h, w = geom.radius_roi.shape
        v, u = np.mgrid[r0 : r0 + h, c0 : c0 + w]
        ang = np.arctan2(v - geom.cal.cy, u - geom.cal.cx)
        ring_roi = np.clip(((ang + np.pi) / (2 * np.pi) * sectors).astype(np.int64), 0, sectors - 1).astype(np.uint8)
        ring_free = ring_roi.ravel()[geom.lines.index[geom.line_free]].astype(np.intp)
    else:
        ring_roi = np.clip((geom.radius_roi - lo) / width, 0, rings - 1).astype(np.uint8)
        ring_free = np.clip((fr - lo) / width, 0, rings - 1).astype(np.intp)
    ring_line = np.zeros(geom.line_free.shape, dtype=np.uint8)
    ring_line[geom.line_free] = ring_free
    zone_code = np.where(geom.annulus.reshape(-1) != 0, ring_roi.reshape(-1) + 1, 0).astype(np.uint8)
    for a in (ring_roi, zone_code, ring_free, ring_line):
        a.setflags(write=False)
    return RingTables(ring_roi, zone_code, ring_free, ring_line, lo, width)


@functools.lru_cache(maxsize=16)
def body_samples(geom: VisionGeometry) -> NDArray[np.intp]:
    """(M,) flat ROI pixel indices of the pixels whose V gives each frame's black level ("levels"
    exposure): the calibration's self-mask shrunk by 3 px (away from its blurred edge), every k-th
    so that at most 2048 remain; (0,) without a self-mask."""
    if geom.cal.self_mask is None:
        return np.zeros(0, dtype=np.intp)
    r0, r1, c0, c1 = geom.roi
    m = geom.cal.self_mask.array()[r0:r1, c0:c1].astype(np.uint8)
    m = cv2.erode(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7)))
    idx = np.flatnonzero(m)
    idx = idx[:: -(-idx.size // 2048) or 1].astype(np.intp)
    idx.setflags(write=False)
    return idx


def body_histogram(roi: NDArray[np.uint8], geom: VisionGeometry) -> NDArray[np.int64]:
    """(256,) the V histogram of the :func:`body_samples` of ``roi`` (the compiled line pass
    counts it in the same walk, :func:`omnilab.vision.kernels.line_pass`)."""
    px = roi.reshape(-1, 3)[body_samples(geom)]
    return np.bincount(px.max(axis=1), minlength=256).astype(np.int64)


class SearchTables(NamedTuple):
    """What the compiled line search (:func:`omnilab.vision.kernels.obstacle_pass`) needs of a
    geometry, as flat ROI arrays (read-only)."""

    bridge_of: NDArray[np.int32]  # (P,) index into side_a/side_b of a mount bridge pixel, else -1 ((1,) without bridges)
    line_bridge: NDArray[np.int32]  # (N, S) bridge_of at each scan-line pixel ((1, 1) without bridges)
    side_a: NDArray[np.intp]  # (K,) the bridges' sides (mount_bridges)
    side_b: NDArray[np.intp]
    seeds: NDArray[np.uint8]  # (P,) 1 in the seed region ((1,) without one: every blob is seeded)
    use_seeds: bool


@functools.lru_cache(maxsize=16)
def _search_tables(geom: VisionGeometry) -> SearchTables:
    """The :class:`SearchTables` of a geometry (cached)."""
    size = geom.annulus.size
    empty = np.zeros(0, dtype=np.intp)
    at, side_a, side_b = geom.bridges if geom.bridges is not None else (empty, empty, empty)
    bridge_of = np.full(size if at.size else 1, -1, dtype=np.int32)
    bridge_of[at] = np.arange(at.size, dtype=np.int32)
    line_bridge = bridge_of[geom.lines.index] if at.size else np.full((1, 1), -1, dtype=np.int32)
    seeds = (geom.seed_mask.ravel().astype(np.uint8) if geom.seed_mask is not None else np.zeros(1, np.uint8))
    side_a, side_b = np.array(side_a, dtype=np.intp), np.array(side_b, dtype=np.intp)
    for a in (bridge_of, line_bridge, side_a, side_b, seeds):
        a.setflags(write=False)
    return SearchTables(bridge_of, line_bridge, side_a, side_b, seeds,
                        geom.seed_mask is not None)


def geometry_for(cal: Calibration, params: VisionParams) -> VisionGeometry:
    """The cached :func:`vision_geometry` of ``cal`` for the table-shaping fields of ``params``."""
    p = params
    return vision_geometry(cal, p.n_lines, p.sample_step_px, p.seed_radius_px, p.max_range, p.mask_margin_px,
                           p.max_start_range, p.min_free_fraction, p.max_blind_gap_deg, p.body_range, p.bridge_px)


# -- the obstacle rule of one frame -------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class BlackLevel:
    """How one frame's obstacle pixels are told (:func:`black_level`): the rule
    (:data:`~omnilab.vision.kernels.RULE_VALUE`: V <= the level of the pixel's ring of radius;
    ``RULE_VALUE_SAT``: and S <= ``s_max``; ``RULE_MASK``: the team's adaptive grey level, as a
    mask of the whole ROI), per ring of :func:`_ring_tables` ``rings``."""

    rule: int
    levels: NDArray[np.uint8]  # (256,) black level (V at most) of each ring index
    rings: int  # rings the levels are given for (1 unless "radial" exposure)
    s_max: int  # 0-255, RULE_VALUE_SAT
    threshold: float  # grey level reported as the result's threshold
    mask: NDArray[np.uint8] | None = None  # (h, w) 0/1, RULE_MASK
    sectors: int = 1  # the zones are sectors of image angle ("levels" exposure with exposure_sectors > 1), rings otherwise
    black: float = math.nan  # grey level, "levels": the frame's black level measured on the body (NaN: not measured)
    floor: tuple[float, ...] = ()  # grey levels, "levels": the floor's level per zone


def not_floor_mask(roi: NDArray[np.uint8], geom: VisionGeometry, p: VisionParams, tone: tuple[float, float, float]
                   ) -> NDArray[np.uint8]:
    """(h, w) uint8 0/1, ``obstacle_class="not_floor"``: the pixels of the searched region that are
    neither carpet nor line (the calibration's :class:`~omnilab.camera.model.FieldColours`), nor ball
    (hue ``ball_hue_lo``-``ball_hue_hi``, S >= ``ball_s_min``, V >= ``red_v_min``), nor red boundary
    (the red band), opened with a 3 x 3 square (a pixel-wide fringe where carpet and line blend is no
    obstacle). Every S and V threshold is taken from the setup's light to this frame's by ``tone``
    (F0, F, gamma): V levels v -> F (v / F0)^gamma, saturations s -> 255 (1 - (1 - s / 255)^gamma)
    (a gain and a gamma curve: a gamma above 1 darkens and saturates every colour, so a fixed
    saturation threshold would take a yellow wall for the ball, a gamma below 1 the ball for an
    obstacle)."""
    c = geom.cal.colours
    if c is None:
        raise ValueError("obstacle_class 'not_floor' needs the carpet's and lines' colours in the calibration "
                         "(colours: learned by `omnilab camera setup`)")
    h, s, v = to_hsv(roi)

    f0, f1, g = tone

    def level(x: float) -> int:
        return int(min(max(round(f1 * (max(x, 0.0) / f0) ** g), 0), 255))

    def sat(x: float) -> int:
        return int(min(max(round(255.0 * (1.0 - (1.0 - x / 255.0) ** g)), 0), 255))

    carpet = colour_mask(h, s, v, (c.floor_hue - c.floor_hue_tol) % 360.0, (c.floor_hue + c.floor_hue_tol) % 360.0,
                         sat(c.floor_s_min), level(c.floor_v_min))
    line = cv2.bitwise_and(at_most(s, sat(c.line_s_max)), at_least(v, level(c.line_v_min)))
    ball = colour_mask(h, s, v, p.ball_hue_lo, p.ball_hue_hi, sat(p.ball_s_min), level(p.red_v_min))
    red = colour_mask(h, s, v, p.red_hue_lo, p.red_hue_hi, sat(p.red_s_min), level(p.red_v_min))
    known = cv2.bitwise_or(cv2.bitwise_or(carpet, line), cv2.bitwise_or(ball, red))
    other = cv2.bitwise_and(1 - known, geom.annulus)
    return cv2.morphologyEx(other, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))


def _tone(roi: NDArray[np.uint8], geom: VisionGeometry, p: VisionParams, hist: NDArray[np.int64]
          ) -> tuple[float, float, float]:
    """(F0, F, gamma): the setup's light to this frame's as a gain and a gamma curve, v -> F (v / F0)^gamma.
    With the setup's levels in the self-mask (B0, F0) and this frame's (B, the body's
    ``black_percentile``; F, the floor's ``floor_percentile``): gamma = ln(F / B) / ln(F0 / B0), the
    curve through both; otherwise gamma 1 and the floor's median V against the setup's
    (``FieldColours.floor_v``), a gain only."""
    c, sm = geom.cal.colours, geom.cal.self_mask
    if sm is not None and sm.floor_level > sm.black_level > 0 and body_samples(geom).size:
        black = body_black(body_histogram(roi, geom), p.black_percentile)
        floor = floor_level(hist.sum(axis=0), p.floor_percentile)
        if floor > black > 0:
            gamma = math.log(floor / black) / math.log(sm.floor_level / sm.black_level)
            return sm.floor_level, floor, min(max(gamma, 0.3), 3.0)
    fv = floor_level(hist.sum(axis=0), 50.0)
    if c is None or fv <= 0:
        return 1.0, 1.0, 1.0
    return c.floor_v, c.floor_v * min(max(fv / c.floor_v, 0.3), 3.0), 1.0


def zones_of(p: VisionParams, geom: VisionGeometry) -> tuple[int, int]:
    """(rings, sectors) of the frame's black level: ``exposure_rings`` rings for "radial" exposure,
    ``exposure_sectors`` sectors for "levels" exposure with a self-mask, else one zone."""
    if p.obstacle_class == "not_floor":
        return 1, 1
    if p.exposure == "radial":
        return p.exposure_rings, 1
    if p.exposure == "levels" and geom.has_mask and p.obstacle_method == "hsv" and p.obstacle_class == "black":
        return 1, p.exposure_sectors
    return 1, 1


def uses_body(p: VisionParams, geom: VisionGeometry) -> bool:
    """Whether :func:`black_level` reads the body's black level ("levels" exposure, a self-mask)."""
    return (p.exposure == "levels" and geom.has_mask and p.obstacle_method == "hsv"
            and p.obstacle_class != "not_floor")


def black_level(roi: NDArray[np.uint8], geom: VisionGeometry, p: VisionParams, hist: NDArray[np.int64],
                body_hist: NDArray[np.int64] | None = None) -> BlackLevel:
    """The frame's obstacle rule from the parameters and ``hist`` (R, 256), the V histogram of the
    free scan-line pixels per ring (R = ``exposure_rings`` for "radial" exposure, else 1), and
    ``body_hist`` (256,), the V histogram of the body's samples (:func:`body_histogram`, computed
    from ``roi`` when not given).

    "radial" exposure: per ring of radius, the floor's brightness (``floor_percentile`` of V on the
    ring's free scan-line pixels) scales ``v_max`` (within the exposure_scale limits); rings with too
    few pixels take the whole frame's; the middle ring's level is reported as ``threshold``. Else
    "floor" exposure scales ``v_max`` by the whole frame's floor brightness, and the obstacle
    method picks the test: the team's adaptive grey level (on the whole ROI), V alone
    (``s_max`` 255) or V and S.

    "levels" exposure (a calibration with a self-mask; without one, the fixed level): the frame's
    black level B is the ``black_percentile`` of V on the robot's own dark parts
    (:func:`body_samples`: the body is in every frame, under the same light and exposure as the
    obstacles), the floor level F per sector (``exposure_sectors``) the ``floor_percentile`` of V
    on the sector's free scan-line pixels (sectors with fewer than 64 take the whole frame's), and
    the black level follows them, at most F - 1, within [1, 254]. With the levels measured at setup
    (``SelfMask.black_level`` B0 and ``floor_level`` F0, written by ``omnilab camera setup``) the
    change of light from the setup's to this frame's is taken as a gain and a gamma curve,
    v -> F (v / F0)^gamma with gamma = ln(F / B) / ln(F0 / B0) (F the sectors' middle one here, 0.3-3),
    and T is the image of the level the "floor" rule gives at the setup's light, T0 = v_max F0 /
    ``floor_reference``: per sector T = F (T0 / F0)^gamma (at the setup's light, the floor rule; a
    body lighter than T0 works as well as a black one). Without them (a mask made otherwise, a file
    from before) T = B + q (F - B), q = (v_max - ``black_reference``) / (``floor_reference`` -
    ``black_reference``), and a body brighter than twice the black level expected from the floor
    (``black_reference`` F / ``floor_reference``) is no black reference: B is that expected level
    (then T = v_max F / ``floor_reference``). A brightness change by a factor g gives g T."""
    if p.obstacle_class == "not_floor":  # whatever is not carpet, line, ball or boundary
        mask = not_floor_mask(roi, geom, p, _tone(roi, geom, p, hist))
        return BlackLevel(RULE_MASK, np.full(256, p.v_max, dtype=np.uint8), 1, 255, float(p.v_max), mask)
    if p.exposure == "radial":  # ring by ring of radius (vignetting, a lamp on one side)
        k = p.exposure_rings
        whole = floor_level(hist.sum(axis=0), p.floor_percentile)
        levels = np.array([floor_level(h, p.floor_percentile) if h.sum() >= 64 else whole for h in hist])
        scale = np.clip(levels / p.floor_reference, p.exposure_scale_min, p.exposure_scale_max)
        thr = np.clip(np.rint(p.v_max * scale), 1, 254).astype(np.uint8)
        lut = np.full(256, thr[-1], dtype=np.uint8)
        lut[:k] = thr
        return BlackLevel(RULE_VALUE, lut, k, 255, float(int(thr[k // 2])))
    if uses_body(p, geom):  # compiled: omnilab.vision.kernels.levels_pass
        has_body = body_samples(geom).size > 0
        if body_hist is None:
            body_hist = body_histogram(roi, geom)
        sm = geom.cal.self_mask
        levels, threshold, black, floors = levels_pass(
            hist, body_hist, has_body, float(p.floor_percentile), float(p.black_percentile), int(p.v_max),
            float(p.floor_reference), float(p.black_reference), float(sm.black_level), float(sm.floor_level))
        k = hist.shape[0]
        rule = RULE_VALUE if p.s_max >= 255 else RULE_VALUE_SAT
        return BlackLevel(rule, levels, k, p.s_max, threshold, None, k if k > 1 else 1, black, tuple(floors.tolist()))
    v_max = p.v_max
    if p.exposure == "floor":  # the black level follows the floor's brightness (exposure, tint)
        scale = floor_level(hist.sum(axis=0), p.floor_percentile) / p.floor_reference
        v_max = int(round(p.v_max * min(max(scale, p.exposure_scale_min), p.exposure_scale_max)))
        v_max = min(max(v_max, 1), 254)
    levels = np.full(256, v_max, dtype=np.uint8)
    if p.obstacle_method == "adaptive_grey":
        black, threshold = obstacle_mask_grey(roi, p.grey_level, p.grey_offset, geom.annulus)
        return BlackLevel(RULE_MASK, levels, 1, 255, threshold, cv2.bitwise_and(black, geom.annulus))
    if p.s_max >= 255:  # the paper's V <= v_max alone
        return BlackLevel(RULE_VALUE, levels, 1, 255, float(v_max))
    return BlackLevel(RULE_VALUE_SAT, levels, 1, p.s_max, float(v_max))


def obstacle_roi_mask(roi: NDArray[np.uint8], geom: VisionGeometry, level: BlackLevel) -> NDArray[np.uint8]:
    """(h, w) uint8 0/1: the obstacle pixels of the whole ROI under ``level`` (the full-image form
    of :func:`omnilab.vision.kernels.is_black`; only the searched region is looked at: the robot
    and the rim are painted out)."""
    ann = geom.annulus
    if level.rule == RULE_MASK:
        return level.mask
    if level.rings > 1:
        zones = _ring_tables(geom, 1, level.rings) if level.sectors > 1 else _ring_tables(geom, level.rings)
        thr_roi = cv2.LUT(zones.ring_roi, level.levels)
        value = cv2.max(cv2.max(roi[..., 0], roi[..., 1]), roi[..., 2])
        black = cv2.min(cv2.compare(value, thr_roi, cv2.CMP_LE), geom.annulus255) // 255
        if level.rule == RULE_VALUE_SAT:
            black = cv2.bitwise_and(black, at_most(to_hsv(roi)[1], level.s_max))
        return black
    v_max = int(level.levels[0])
    if level.rule == RULE_VALUE:  # no HSV conversion needed
        return value_at_most(roi, v_max, ann)
    _, s, v = to_hsv(roi)
    return cv2.bitwise_and(obstacle_mask_hsv(s, v, v_max, level.s_max), ann)


def with_bridges(black: NDArray[np.uint8], geom: VisionGeometry) -> NDArray[np.bool_]:
    """(h, w) bool: the noise filter's mask, ``black`` with the mount bridges whose two sides are
    black joined in (:func:`mount_bridges`: the filter judges the obstacle a thin mount cuts
    across as one)."""
    mask_b = black.view(bool)
    if geom.bridges is not None and geom.bridges[0].size:
        at, side_a, side_b = geom.bridges
        flat = black.reshape(-1)
        joined = np.take(flat, side_a) & np.take(flat, side_b)
        if joined.any():
            mask_b = black.copy().view(bool)
            mask_b.reshape(-1)[at[joined.view(bool)]] = True
    return mask_b


# -- results ------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class VisionResult:
    """The debug record of one frame: masks, blobs, the scans and timings.

    Masks are held in the annulus's bounding box (``geometry.roi``); the properties give them
    as full (H, W) bool images. ``ok`` is False when the frame was unusable (``problem`` says
    why); the scan is then empty (all inf) and must not be driven on.

    The scans read only the scan-line pixels and the blobs they touch, so the whole-ROI masks
    (``obstacle_roi``, ``blob_mask``, ``blobs`` and the kept/removed masks; the colour masks
    ``boundary_roi``, ``blue_roi``, ``yellow_roi``) are computed on first use from
    ``image_roi``, the frame's own copy of its pixels in the ROI, by the same rules.
    """

    geometry: VisionGeometry
    params: VisionParams
    level: BlackLevel  # the frame's obstacle rule (black levels per ring, or the adaptive grey mask)
    image_roi: NDArray[np.uint8]  # (h, w, 3) BGR: a copy of the frame in the ROI
    scan: Scan
    hit_index: NDArray[np.int64]  # (N,) index along each line of its first obstacle pixel, -1 none
    boundary_index: NDArray[np.int64]  # (N,) the same for the red boundary
    threshold: float  # grey level used for black (v_max, or the adaptive threshold)
    timings: dict[str, float] = field(default_factory=dict)  # s per stage, plus "total"
    ok: bool = True
    problem: str = ""
    health: HealthCheck | None = None  # the frame-health figures (dark, washed-out share, contrast)
    behind_mount: NDArray[np.bool_] | None = None  # (N,) the hit lies just past a hidden stretch (mount); None: not looked at
    mount_estimated: NDArray[np.bool_] | None = None  # (N,) ... and its range was estimated from the neighbouring lines
    blob_filter: BlobFilter | None = None  # the noise filter on the whole ROI when the per-frame path ran it ("label", "literal"), else None (see blobs)

    @functools.cached_property
    def obstacle_roi(self) -> NDArray[np.uint8]:
        """(h, w) 0/1 binarised obstacle mask inside the searched region (computed on first use:
        the compiled per-frame path judges only the pixels it reads, by the same rule)."""
        return obstacle_roi_mask(self.image_roi, self.geometry, self.level)

    @functools.cached_property
    def blob_mask(self) -> NDArray[np.bool_]:
        """(h, w) bool: the mask the noise filter is given (obstacles, mount bridges joined)."""
        return with_bridges(self.obstacle_roi, self.geometry)

    @functools.cached_property
    def blobs(self) -> BlobFilter:
        """The noise filter on the whole ROI (computed on first use when the per-frame path searched
        only the blobs the scan lines touch: the keep decision is the same, pixel for pixel)."""
        if self.blob_filter is not None:
            return self.blob_filter
        return filter_blobs_fast(self.blob_mask, self.params.min_blob_px, seed_index=self.geometry.seed_index)

    @property
    def blind_ranges(self) -> NDArray[np.float64]:
        """(N,) m: where each scan line's view of the floor begins (the body's edge along it)."""
        return self.geometry.start_distance

    @property
    def at_body_edge(self) -> NDArray[np.bool_]:
        """(N,) bool: the line's hit is on its first pixel past the body (with a self-mask), so
        its range is the estimate ``body_range``, not a measured edge."""
        g = self.geometry
        return g.has_mask & (self.hit_index == g.line_start) & np.isfinite(self.scan.ranges)

    @property
    def guessed(self) -> NDArray[np.bool_]:
        """(N,) bool: the line's range is a guess, not a seen edge: at the body's edge
        (``body_range``) or past the mount with no estimate from the neighbours (the nearest it
        could be)."""
        g = self.at_body_edge
        if self.behind_mount is not None:
            g = g | (self.behind_mount & ~self.mount_estimated)
        elif self.geometry.has_mask and self.params.behind_mount == "nearest":
            n = np.arange(self.hit_index.shape[0])
            f = np.maximum(self.hit_index, 0)
            past = (self.hit_index >= 0) & (self.geometry.hidden_distance[n, f] < self.geometry.lines.distance[n, f])
            g = g | (past & np.isfinite(self.scan.ranges))
        return g

    @functools.cached_property
    def hsv_roi(self) -> tuple[NDArray[np.uint8], NDArray[np.uint8], NDArray[np.uint8]]:
        """(H, S, V) planes of ``image_roi`` (:func:`to_hsv`)."""
        return to_hsv(self.image_roi)

    def _colour_roi(self, lo_deg: float, hi_deg: float, s_min: int, v_min: int) -> NDArray[np.uint8]:
        mask = colour_mask(*self.hsv_roi, lo_deg, hi_deg, s_min, v_min)
        return cv2.bitwise_and(mask, self.geometry.annulus)

    @functools.cached_property
    def boundary_roi(self) -> NDArray[np.uint8]:
        """(h, w) 0/1 red boundary mask inside the annulus."""
        p = self.params
        return self._colour_roi(p.red_hue_lo, p.red_hue_hi, p.red_s_min, p.red_v_min)

    @functools.cached_property
    def blue_roi(self) -> NDArray[np.uint8]:
        """(h, w) 0/1 blue goal mask inside the annulus."""
        p = self.params
        return self._colour_roi(p.blue_hue_lo, p.blue_hue_hi, p.goal_s_min, p.goal_v_min)

    @functools.cached_property
    def yellow_roi(self) -> NDArray[np.uint8]:
        """(h, w) 0/1 yellow goal mask inside the annulus."""
        p = self.params
        return self._colour_roi(p.yellow_hue_lo, p.yellow_hue_hi, p.goal_s_min, p.goal_v_min)

    @functools.cached_property
    def obstacle_mask(self) -> NDArray[np.bool_]:
        return self.geometry.full(self.obstacle_roi)

    @functools.cached_property
    def kept_mask(self) -> NDArray[np.bool_]:
        """Obstacle pixels of the blobs kept by the noise filter."""
        return self.geometry.full(self.blobs.kept_mask)

    @functools.cached_property
    def removed_mask(self) -> NDArray[np.bool_]:
        """Obstacle pixels removed as noise."""
        return self.geometry.full(self.blobs.removed_mask)

    @functools.cached_property
    def boundary_mask(self) -> NDArray[np.bool_]:
        return self.geometry.full(self.boundary_roi)

    @functools.cached_property
    def blue_mask(self) -> NDArray[np.bool_]:
        return self.geometry.full(self.blue_roi)

    @functools.cached_property
    def yellow_mask(self) -> NDArray[np.bool_]:
        return self.geometry.full(self.yellow_roi)


# -- per-frame functions ------------------------------------------------------------------------

def check_frame(image_bgr: object, cal: Calibration) -> NDArray[np.uint8]:
    """The frame as a (H, W, 3) uint8 array, or ``ValueError`` naming what is wrong."""
    if not isinstance(image_bgr, np.ndarray):
        raise ValueError(f"image must be a numpy array, got {type(image_bgr).__name__}")
    if image_bgr.size == 0:
        raise ValueError(f"image is empty (shape {image_bgr.shape})")
    if image_bgr.dtype != np.uint8:
        raise ValueError(f"image must be uint8 (8-bit BGR), got dtype {image_bgr.dtype}")
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3) BGR, got shape {image_bgr.shape}")
    cal.check_image(image_bgr)
    return image_bgr


def scan_from_hits(hits: NDArray[np.bool_], lines: ScanLines, max_range: float, min_run: int = 1,
                   distance: NDArray[np.float64] | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """First hit along each line: (ranges (N,) m, hit_px (N, 2) px, index (N,) or -1).

    ``hits`` (N, S) bool, True where the line's s-th pixel is an obstacle; with ``min_run`` > 1
    a hit is the first of ``min_run`` obstacle pixels in a row (a single-pixel sliver of a box
    corner next to the line is then ignored). Ranges beyond ``max_range`` (or above the
    horizon) are inf with NaN pixels. ``distance`` (N, S) m replaces ``lines.distance`` as the
    range a hit at each pixel is reported at (:attr:`VisionGeometry.hidden_distance`).
    """
    if min_run > 1:
        run = hits.copy()
        for k in range(1, min_run):
            run[:, :-k] &= hits[:, k:]
            run[:, -k:] = False
        hits = run
    first = hits.argmax(axis=1)
    found = hits[np.arange(hits.shape[0]), first]
    return scan_from_first(np.where(found, first, -1), lines, max_range, distance)


def scan_from_first(first: NDArray[np.int64], lines: ScanLines, max_range: float,
                    distance: NDArray[np.float64] | None = None
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """:func:`scan_from_hits` from each line's first hit index ``first`` (N,) (-1: none)."""
    return first_ranges(np.asarray(first, dtype=np.int64), lines.distance if distance is None else distance,
                        lines.entry_px, float(max_range))  # compiled: omnilab.vision.kernels


EDGE_FLOOR_PX = (2, 5)  # px: the pixels this far before the first obstacle pixel give the local floor level (median of V)
EDGE_BLACK_PX = 3  # px: the first obstacle pixel and the next ones, this many in all, give the local black level (min of V)
EDGE_MIN_CONTRAST = 10.0  # grey levels: a floor level less than this above the black level is not refined


def refine_edges(px: NDArray[np.uint8], index: NDArray[np.intp], distance: NDArray[np.float64], free: NDArray[np.bool_],
                 hit_index: NDArray[np.int64], ranges: NDArray[np.float64], level: float, window: int = 3,
                 max_range: float = np.inf) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Sub-pixel edges: each line's range moved to where its brightness crosses a level between
    the local floor and the local black level (``VisionParams.edge_level``).

    A fixed black level (``v_max``) is met where a blurred edge has fallen most of the way from
    the floor's brightness to the box's, and where exactly depends on how bright the floor and
    the box are there (a lit box face, a dim corner of the image) and on how wide the blur is
    (lens, motion, JPEG): the first obstacle pixel comes up to a pixel or two late, or early. Here
    each line with a hit seen directly is looked at along its own pixels: the local floor level F
    is the median of V over the pixels 2 to 5 before its first obstacle pixel, the local black
    level B the minimum of V over that pixel and the next two, and the edge is placed where V
    crosses L = B + ``level`` (F - B) (``level`` 0.5: halfway, where a symmetric blur puts a step
    edge), within ``window`` pixels before the first obstacle pixel: linear interpolation between
    the centres of the last pixel above L and the first at or below it (a pixel's centre along the
    line is midway between its entry and the next pixel's). A sharp step (F then B) at ``level``
    0.5 gives back the first obstacle pixel's entry.

    Lines are left as they were when any pixel of that neighbourhood (from ``max(5, window + 1)``
    before the hit to 2 after it) is not free (the body's edge, the mount: those ranges are estimates, not edges), when F - B is
    below ``EDGE_MIN_CONTRAST``, when V stays at or below L over the whole window (a dark stretch,
    e.g. a shadow, not an edge), or when the crossing lies beyond ``max_range``.

    ``px`` (M, 3) uint8 the ROI's BGR pixels and ``index`` (N, S) each line pixel's flat index into
    them (:attr:`ScanLines.index`): V = max(B, G, R) is read at the neighbourhoods only (a gather of
    all the lines' pixels would cost more than the rest of the step), ``distance`` (N, S) m entry distances
    (:class:`ScanLines`), ``free`` (N, S) pixels a hit may be found on, ``hit_index`` (N,) first
    obstacle pixel (-1 none), ``ranges`` (N,) m. Returns (ranges (N,) m, refined (N,) bool)."""
    return edge_pass(px, index, distance, free, np.asarray(hit_index, dtype=np.int64),
                     np.asarray(ranges, dtype=np.float64), float(level), int(window), float(max_range),
                     EDGE_FLOOR_PX[0], EDGE_FLOOR_PX[1], EDGE_BLACK_PX, EDGE_MIN_CONTRAST)  # compiled: vision_kernels


@functools.lru_cache(maxsize=16)
def fringe_partners(geom: VisionGeometry) -> NDArray[np.int64]:
    """(2, N, S) for :func:`drop_mount_fringe` and the compiled line search: for each line pixel,
    the index along its line of the pixel whose hit its own hit needs, -1 none. [0]: the last free
    pixel before a hidden stretch (the mount) needs the first free pixel past that stretch (none
    when no free pixel follows); [1]: the first free pixel after a hidden stretch needs the next
    pixel (none at the line array's end)."""
    free = geom.line_free
    n, s = free.shape
    real = geom.lines.index != geom.lines.pad_index
    past = np.arange(s)[None, :] >= geom.line_start[:, None]
    hidden = ~free & past & real
    out = np.full((2, n, s), -1, dtype=np.int64)
    nxt = np.full(n, -1, dtype=np.int64)  # the next free pixel at or after k+1, scanning from the end
    for k in range(s - 2, -1, -1):  # once per calibration
        nxt = np.where(free[:, k + 1], k + 1, nxt)
        out[0, :, k] = np.where(free[:, k] & hidden[:, k + 1], nxt, -1)
    after = np.zeros((n, s), dtype=bool)
    after[:, 1:-1] = free[:, 1:-1] & hidden[:, :-2]
    out[1] = np.where(after, np.arange(s)[None, :] + 1, -1)
    out.setflags(write=False)
    return out


def drop_mount_fringe(hits: NDArray[np.bool_], geom: VisionGeometry) -> NDArray[np.bool_]:
    """The hits (N, S) without the mount's fringe (``VisionParams.fringe_check``).

    Lens blur and JPEG darken the pixels beside the rod and the struts, which are dark: a pixel
    just outside the self-mask may pass the black level, and along a strut such pixels form a
    blob big enough for the noise filter. A box's edge next to the mount is told from that fringe
    by the box going on across the mount: a hit on the last free pixel before a hidden stretch
    counts only if the first free pixel past the stretch is a hit too, and a hit on the first free
    pixel after a hidden stretch only if the next pixel is a hit too (a box seen past a strut
    is more than one pixel deep); :func:`fringe_partners` names those pixels. Both are judged on
    ``hits`` as given; a pixel at the line's end has no next pixel and is left as it is. (The
    compiled line search applies the same rule where it reads a hit.)"""
    rows = np.arange(hits.shape[0])[:, None]
    out = hits
    for partner in fringe_partners(geom):
        bad = hits & (partner >= 0) & ~hits[rows, np.maximum(partner, 0)]
        if bad.any():
            out = out & ~bad
    return out


def mount_estimates(ranges: NDArray[np.float64], hit_index: NDArray[np.int64], geom: VisionGeometry,
                    max_range: float, k: int = 2, tolerance: float = 0.1
                    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
    """Ranges of hits just past a stretch the mount hides, estimated from the neighbouring lines.

    A line whose first obstacle pixel comes right after hidden pixels (a strut, the rod) knows
    only that the obstacle's edge lies between ``lo``, where the hidden stretch began (what
    ``ranges`` holds, the nearest it can be), and ``hi``, where the obstacle is seen. A box's
    edge is continuous across a thin strut, so the nearest lines within ``k`` to each side whose
    hits were seen directly (not past the mount, not at the body's edge) and lie within
    [lo (1 - tolerance), hi (1 + tolerance)] give it: with one on each side, the edge is
    interpolated between them by line index; with one side only, that line's range is taken.
    The estimate is kept within [lo, hi]. Lines with no such neighbour keep ``lo``.

    Returns (ranges (N,) m, behind (N,) the hit is past a hidden stretch, estimated (N,) the
    range was estimated). Runs compiled (:func:`omnilab.vision.kernels.mount_pass`); the tests
    compare it with this rule written in numpy."""
    return mount_pass(np.asarray(ranges, dtype=np.float64), np.asarray(hit_index, dtype=np.int64), geom.lines.distance,
                      geom.hidden_distance, np.asarray(geom.line_start, dtype=np.int64), float(max_range), int(k),
                      float(tolerance))


def process_frame(image_bgr: NDArray[np.uint8], cal: Calibration, params: VisionParams = VisionParams(),
                  time_s: float = 0.0, geometry: VisionGeometry | None = None) -> VisionResult:
    """The whole vision stage on one BGR frame: masks, noise filter, scan and boundary scan.

    ``image_bgr`` (H, W, 3) uint8 of the calibration's size; ``time_s`` s is stamped on the
    scan. Raises ``ValueError`` for a frame of the wrong type, shape, dtype or size; returns a
    result flagged ``ok=False`` (empty scan) for a frame too dark to see in.
    """
    t_start = time.perf_counter()
    image = check_frame(image_bgr, cal)
    p = params
    geom = geometry or geometry_for(cal, p)
    timings: dict[str, float] = {}
    lines = geom.lines

    t0 = time.perf_counter()
    roi = geom.crop(image).copy()  # the result's own copy, for the lazy whole-ROI masks
    px = roi.reshape(-1, 3)
    n_rings, n_sectors = zones_of(p, geom)
    rings = _ring_tables(geom, n_rings, n_sectors)
    n_rings *= n_sectors  # zones (one of the two is 1)
    red_start, red_width = hue_codes(p.red_hue_lo, p.red_hue_hi)
    hp = p.health
    # The scan-line pixels' HSV (all the boundary scan and the frame's health need: HSV is per
    # pixel), the health counts and the floor's brightness on the free pixels, the first red pixels.
    body = body_samples(geom) if uses_body(p, geom) else NO_BODY
    red_first, hist, n_free, n_dark, n_bright, body_hist = line_pass(
        px, lines.index, lines.count, geom.line_free, rings.ring_line, n_rings,
        red_start, red_width, p.red_s_min, p.red_v_min, hp.dark_level, hp.bright_level, hp.bright_s_max, body)
    if p.boundary_max_width > 0:  # the red boundary only where it looks like a line on the floor
        red_first = boundary_pass(px, lines.index, lines.count, geom.line_free, lines.distance, red_start, red_width,
                                  p.red_s_min, p.red_v_min, p.boundary_max_width, p.v_max)
    t1 = time.perf_counter()
    timings["hsv"] = t1 - t0

    health = check_counts(n_free, n_dark, n_bright, contrast_of(image, hp.contrast_step), hp)
    level = black_level(roi, geom, p, hist, body_hist)  # the frame's obstacle rule (exposure, method)
    t2 = time.perf_counter()
    timings["masks"] = t2 - t1

    ok, problem = health.ok, health.problem
    if ok and geom.coverage_problem:
        ok, problem = False, geom.coverage_problem

    b_ranges, b_px, b_index = scan_from_first(red_first, lines, p.max_range,
                                              distance=geom.hidden_distance if p.behind_mount != "seen" else None)
    t3 = time.perf_counter()
    timings["boundary"] = t3 - t2

    blobs = None
    use_fringe = p.fringe_check and geom.has_mask  # the mount's fringe is no hit (drop_mount_fringe)
    if p.filter == "fast":  # only the line pixels and the blobs they touch (omnilab.vision.kernels)
        t = _search_tables(geom)
        reach = b_ranges if p.stop_at_boundary else np.full(lines.n, np.inf)
        fringe = fringe_partners(geom) if use_fringe else NO_FRINGE
        mask = level.mask.reshape(-1) if level.rule == RULE_MASK else np.zeros(1, np.uint8)
        h, w = roi.shape[:2]
        first = obstacle_pass(px, h, w, lines.index, geom.line_map, lines.count, geom.line_free, geom.has_mask, lines.distance,
                              reach, rings.zone_code, level.levels, level.rule, level.s_max,
                              mask, t.bridge_of, t.line_bridge, t.side_a, t.side_b, t.seeds, t.use_seeds, p.min_blob_px,
                              p.min_hit_run, fringe, use_fringe)
    else:  # the readable form: the whole ROI thresholded and labelled
        mask_b = with_bridges(obstacle_roi_mask(roi, geom, level), geom)
        blobs = (filter_blobs_fast(mask_b, p.min_blob_px, seed_index=geom.seed_index) if p.filter == "label"
                 else filter_blobs_literal(mask_b, p.min_blob_px, geom.seed_mask))
        hits = np.take(blobs.keep, geom.on_lines(blobs.labels))
        if geom.has_mask:  # only the scan-line pixels a hit may be found on
            hits &= geom.line_free
        if p.stop_at_boundary:  # the field ends at the red line: what lies beyond is not an obstacle
            hits &= lines.distance <= b_ranges[:, None]
        if use_fringe:
            hits = drop_mount_fringe(hits, geom)
        first = scan_from_hits(hits, lines, p.max_range, p.min_hit_run)[2]
    t4 = time.perf_counter()
    timings["blobs"] = t4 - t3

    # the ranges, sub-pixel edges, estimates behind the mount, unusable lines: one compiled call
    neighbours = geom.has_mask and p.behind_mount == "neighbours"
    usable = geom.line_usable
    ranges, hit_px, hit_index, behind, estimated, b_ranges, b_px, b_index = scan_pass(
        first, geom.hidden_distance if geom.has_mask and p.behind_mount != "seen" else lines.distance,
        lines.entry_px, float(p.max_range), px, lines.index, lines.distance, geom.line_free, float(p.edge_level),
        int(p.edge_window_px), EDGE_FLOOR_PX[0], EDGE_FLOOR_PX[1], EDGE_BLACK_PX, EDGE_MIN_CONTRAST, neighbours,
        geom.hidden_distance, geom.line_start, int(p.neighbour_lines), float(p.neighbour_tolerance), usable,
        b_ranges, b_px, b_index)
    if not neighbours:
        behind = estimated = None
    t5 = time.perf_counter()
    timings["scan"] = t5 - t4

    if not ok:
        ranges = b_ranges = np.full(lines.n, np.inf)
        hit_px = b_px = np.full((lines.n, 2), np.nan)
    scan = Scan(angles=lines.angles, ranges=ranges, boundary=b_ranges, max_range=p.max_range,
                time=time_s, hit_px=hit_px, boundary_px=b_px, usable=usable)
    timings["total"] = time.perf_counter() - t_start
    return VisionResult(geom, p, level, roi, scan, hit_index, b_index, level.threshold, timings, ok, problem,
                        health, behind, estimated, blobs)


class Vision:
    """The vision stage bound to one calibration: holds its tables, one :meth:`process` a frame."""

    def __init__(self, cal: Calibration, params: VisionParams = VisionParams()) -> None:
        if not isinstance(cal, Calibration):
            raise TypeError(f"cal must be a Calibration, got {type(cal).__name__}")
        if not isinstance(params, VisionParams):
            raise TypeError(f"params must be VisionParams, got {type(params).__name__}")
        if params.obstacle_class == "not_floor" and cal.colours is None:
            raise ValueError("obstacle_class 'not_floor' needs the carpet's and lines' colours in the calibration "
                             "(colours: learned by `omnilab camera setup`)")
        self.cal = cal
        self.params = params
        self.geometry = geometry_for(cal, params)

    def process(self, image_bgr: NDArray[np.uint8], time: float = 0.0) -> VisionResult:
        """One frame (BGR, the calibration's size) -> :class:`VisionResult`; ``time`` in s."""
        return process_frame(image_bgr, self.cal, self.params, time, self.geometry)

    def with_params(self, params: VisionParams) -> Vision:
        """A new stage with other parameters (tables shared through the cache)."""
        return Vision(self.cal, params)


def literal_filter(result: VisionResult) -> BlobFilter:
    """Re-run the literal BFS on a result's obstacle mask (for teaching and comparison)."""
    return filter_blobs_literal(result.blob_mask, result.params.min_blob_px,
                                result.geometry.seed_mask, record_order=True)
