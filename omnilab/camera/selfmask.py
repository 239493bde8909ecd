"""Making a self-mask: the pixels of the robot's own body, mirror rod, struts and cables.

:func:`setup_camera` (``omnilab camera setup``) finds them from a handful of frames taken while the
robot moves and turns, by several cues, each of which fails somewhere the others do not
(:func:`mask_cues`):

- **views** (:func:`distinct_views`): near-duplicate frames (the same view, only noise and
  compression differ) are one view, not two: they would make the moving world look still.
- **sessions** (:func:`rim_sessions`): the mirror rim is fitted on every frame; frames whose rim
  centres disagree come from different recording sessions (the camera was moved or remounted),
  and one calibration belongs to one session. Setup uses the largest session and names the others.
- **stillness** (:func:`mask_from_frames`): after each frame's exposure is divided out, a pixel
  whose colour varies over the views by no more than the sensor's noise stays put while the world
  moves past: the robot's own. Needs a few distinct views and a floor with texture that moves; a
  uniform carpet that never changes under a pixel looks still too (and JPEG noise makes a real
  body look less still), so this cue is trusted only beside the body and along the mount found by
  the cues below.
- **rays** (:func:`ray_body`): the carpet's colour is learned from the views (:func:`learn_floor`);
  along each ray from the centre, everything up to where the floor's colour takes over (60 % of the
  next ``floor_run_px``) is the body (dark, unsaturated or of another colour, and connected to the
  centre by construction), and on through the body's blurred edge until the carpet's saturation is
  reached (``edge_saturation``), voted over the views (more than half of them: an obstacle touching
  the body's image in one view, or in half of them, is not the body); a floor-coloured run followed by
  what no view shows floor-coloured (the robot's own) is a patch inside the body (a green board in
  the camera ring), not the floor, and so is one followed within ``gap_px`` by ``floor_run_px`` of the
  robot's own (a window in a plate through which the carpet shows).
- **thin structures** (:func:`thin_structures`): rods and struts are thin, dark and straight: a
  morphological black-hat finds dark bands narrower than ``thin_max_px`` that are darker than the
  floor, in most views, and long (``thin_min_length_px``): radial rods and tangential struts alike.
- **body shape** (:func:`body_shape`): what only a minority of the views put inside the body along
  the rays joins it where it is wide: the pixels that at least ``shape_vote`` of the views put inside
  the body, or at least ``plate_vote`` of them (and 2) whose body ends no more than ``plate_px``
  beyond the majority's (:func:`near_votes`), opened by a disc of radius ``shape_open_px``, the part
  holding the centre. A clear plate shows the carpet in some views and what lies on or under it in
  others, along a wide arc hugging the body; an obstacle, the ball or a cable against the body in a
  view or two is narrow, or goes on far past the body's end (the world goes on), and stays out.
- **body hull** (:func:`body_hull`): a camera ring and the plate it sits on are convex, but where
  the plate is clear the carpet shows through it and the rays cue stops at the ring. The dents of
  the body's convex hull (rods, struts and cables left out) are taken up to ``hull_px`` from the
  body, each one only if it stays put (median temporal spread at most ``hull_still``): the carpet
  seen through a plate over the robot's own patch of floor does, a concave notch of an irregular
  body that the world moves through does not. Needs 3 distinct views.

The mask is the ray body, the thin structures, the still pixels that touch them, the body shape
and the hull's still dents; then the
checks (:class:`CameraSetup`): setup **refuses** a mask that is empty, covers more than
``max_share`` of the image or leaves the centre region uncovered, and frames whose rim fits all
disagree (the rim is not found, or the camera moves against the mirror: ``keep_rim`` takes a rim
judged by hand instead), and **warns** when the inner radius collapses (a gap in the mask lets a
ray reach the centre), when the mask reaches far out over a wide sector (``reach_share``,
``reach_deg``: a hand holding the camera), when there are fewer than ``min_views`` distinct views,
when the frames come from several sessions, or when the cues disagree. Edits (grow, shrink, polygons added or removed: :class:`MaskEdit`) come before the
checks, which judge the mask that will be saved. Setup also writes what the vision stage needs of
the setup's light and colours: the body's black and the floor's level (:func:`setup_levels`, for
the "levels" black level) and the carpet's and lines' colours (:func:`learn_colours`, for
``obstacle_class="not_floor"``).

Other ways to make or change a mask, all giving an (H, W) bool array for
:meth:`Calibration.with_self_mask`: :func:`mask_from_polygons` (drawn outlines and polylines with
a width) and :func:`edit_mask` (notebook 01's editing cell).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from omnilab.camera.model import Calibration, FieldColours
from omnilab.params import Params, check_count, check_positive, check_range

Polygon = NDArray[np.float64]  # (K, 2) (u, v) px


def _check_frames(frames: Sequence[NDArray[np.uint8]]) -> NDArray[np.uint8]:
    if len(frames) < 3:
        raise ValueError(f"a self-mask needs at least 3 frames (8-16 recommended), got {len(frames)}")
    shapes = {np.asarray(f).shape for f in frames}
    if len(shapes) != 1:
        raise ValueError(f"frames must all have one size, got {sorted(shapes)}")
    stack = np.stack([np.asarray(f) for f in frames])
    if stack.dtype != np.uint8 or stack.ndim != 4 or stack.shape[3] != 3:
        raise ValueError(f"frames must be (H, W, 3) uint8 BGR images, got {stack.dtype} {stack.shape[1:]}")
    return stack


def exposure_gains(frames: Sequence[NDArray[np.uint8]], region: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """(K,) each frame's exposure relative to the frames' per-pixel median: the mode of the
    per-pixel brightness ratio (frame over median, pixels brighter than 20 inside ``region``).
    The robot's own pixels all change by exactly the exposure's ratio while the world's
    ratios scatter, so the ratios of the robot's pixels make the histogram's peak."""
    stack = _check_frames(frames)
    grey = stack.astype(np.float32).mean(axis=3)
    med = np.median(grey, axis=0)
    sel = med > 20.0
    if region is not None:
        sel &= region
    if not sel.any():
        return np.ones(len(stack))
    bins = np.arange(-0.7, 0.7 + 1e-9, 0.004)
    gains = []
    for g in grey:
        lr = np.log(np.maximum(g[sel], 1.0) / med[sel])
        hist, edges = np.histogram(lr, bins=bins)
        hist = np.convolve(hist, np.ones(3), mode="same")
        i = int(np.argmax(hist))
        gains.append(float(np.exp(0.5 * (edges[i] + edges[i + 1]))))
    return np.asarray(gains)


def temporal_spread(frames: Sequence[NDArray[np.uint8]], region: NDArray[np.bool_] | None = None
                    ) -> NDArray[np.float32]:
    """(H, W) grey levels: the largest over B, G, R of each pixel's std over the frames, after
    each frame is divided by its exposure (:func:`exposure_gains`, measured inside ``region``)."""
    stack = _check_frames(frames)
    gains = exposure_gains(stack, region)
    f = stack.astype(np.float32)
    f *= (1.0 / gains)[:, None, None, None].astype(np.float32)
    return f.std(axis=0).max(axis=2)


def mask_from_frames(frames: Sequence[NDArray[np.uint8]], cal: Calibration | None = None, core_std: float = 6.0,
                     edge_std: float = 20.0, edge_ratio: float = 0.3, neighbourhood_px: int = 4, min_area_px: int = 40,
                     close_px: int = 1) -> NDArray[np.bool_]:
    """The robot's own pixels from frames taken while it moves or turns (module docstring).

    A pixel is the robot's when its temporal spread (:func:`temporal_spread`) is at most
    ``core_std`` (the sensor's noise and compression: the colour stays put), or when it is at
    most ``edge_ratio`` of the largest spread within ``neighbourhood_px`` (and at most
    ``edge_std``) and it touches such a
    core pixel: an edge pixel that blends the robot (weight a) with the moving world has a
    spread (1 - a) times the world's, so ``edge_ratio`` 0.3 keeps the pixels that are at least
    70 % robot; ``edge_std`` keeps still stretches of the world out. ``cal`` (optional) limits the mask to the mirror disc
    (``outer_radius_px`` around the centre): outside it the image is dark and still, but not
    the robot.
    """
    stack = _check_frames(frames)
    h, w = stack.shape[1:3]
    disc = None
    if cal is not None:
        cal.check_image(stack[0])
        v, u = np.mgrid[0:h, 0:w]
        disc = np.hypot(u - cal.cx, v - cal.cy) <= cal.outer_radius_px
    spread = temporal_spread(stack, disc)
    k = 2 * neighbourhood_px + 1
    local_max = cv2.dilate(spread, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)))
    core = spread <= core_std
    cand = (core | ((spread <= edge_ratio * local_max) & (spread <= edge_std))).astype(np.uint8)
    if disc is not None:
        core &= disc
        cand &= disc.astype(np.uint8)
    # hysteresis: candidate components that contain a core pixel
    n, labels = cv2.connectedComponents(cand, connectivity=8)
    has_core = np.zeros(n, dtype=bool)
    has_core[np.unique(labels[core])] = True
    has_core[0] = False
    mask = has_core[labels].astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    keep = stats[:, cv2.CC_STAT_AREA] >= min_area_px  # specks of still world are dropped
    keep[0] = False
    mask = keep[labels].astype(np.uint8)
    if close_px > 0:
        kc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_px + 1, 2 * close_px + 1))
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kc)
    if disc is not None:
        mask &= disc.astype(np.uint8)
    return mask.astype(bool)


def mask_from_polygons(shape: tuple[int, int], polygons: Sequence[Polygon] = (),
                       polylines: Sequence[tuple[Polygon, float]] = ()) -> NDArray[np.bool_]:
    """(H, W) bool: the filled ``polygons`` ((K, 2) (u, v) px outlines: the body) and the
    ``polylines`` ((points, width px): rod, struts, cables)."""
    h, w = shape
    out = np.zeros((h, w), dtype=np.uint8)
    for p in polygons:
        p = np.asarray(p, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
            raise ValueError(f"a polygon needs (K >= 3, 2) (u, v) points, got shape {p.shape}")
        cv2.fillPoly(out, [np.rint(p * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    for pts, width in polylines:
        pts = np.asarray(pts, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"a polyline needs (K >= 2, 2) (u, v) points, got shape {pts.shape}")
        if not width > 0:
            raise ValueError(f"a polyline's width must be positive px, got {width}")
        cv2.polylines(out, [np.rint(pts * 16).astype(np.int32)], False, 1, thickness=max(1, int(round(width))),
                      lineType=cv2.LINE_8, shift=4)
    return out.astype(bool)


def edit_mask(mask: NDArray[np.bool_], add: Sequence[Polygon] = (), remove: Sequence[Polygon] = ()) -> NDArray[np.bool_]:
    """A copy of ``mask`` with the polygons ``add`` set and ``remove`` cleared."""
    m = np.asarray(mask, dtype=bool).copy()
    if add:
        m |= mask_from_polygons(m.shape, add)
    if remove:
        m &= ~mask_from_polygons(m.shape, remove)
    return m


def iou(a: NDArray[np.bool_], b: NDArray[np.bool_]) -> float:
    """Intersection over union of two masks (1.0 for two empty masks)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = int((a | b).sum())
    return 1.0 if union == 0 else int((a & b).sum()) / union


def body_end_radius(mask: NDArray[np.bool_], cx: float, cy: float, angles_image: NDArray[np.float64],
                    max_radius: float, step: float = 0.5) -> NDArray[np.float64]:
    """(A,) px: along each ray from (cx, cy) at image angle ``angles_image`` (rad), the radius
    of the first sample past the run of mask pixels the ray starts in (0 if it starts off the
    mask; ``max_radius`` if the mask never ends)."""
    h, w = mask.shape
    r = np.arange(0.0, max_radius + 1e-9, step)
    u = np.rint(cx + np.cos(angles_image)[:, None] * r[None, :]).astype(np.int64)
    v = np.rint(cy + np.sin(angles_image)[:, None] * r[None, :]).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    on = np.zeros(u.shape, dtype=bool)
    on[inside] = mask[v[inside], u[inside]]
    off = ~on
    first = np.where(off.any(axis=1), off.argmax(axis=1), r.size - 1)
    return r[first]



# -- the cues ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class MaskOptions(Params):
    """Settings of the self-mask's cues and checks (:func:`mask_cues`, :func:`setup_camera`)."""

    duplicate_level: float = 15.0  # grey levels: a pixel changed between two frames by more than this (blurred, exposure divided out) ...
    duplicate_share: float = 0.01  # 0-1: ... on less than this share of the mirror disc: the frames are one view
    rim_tolerance_px: float = 6.0  # px: frames whose rim centres lie farther apart belong to different sessions
    core_std: float = 6.0  # grey levels, stillness: a pixel varying no more than this over the views stays put
    edge_std: float = 20.0  # grey levels, stillness: edge pixels up to this join it (mask_from_frames)
    min_views: int = 5  # distinct views below which setup warns (the stillness cue needs at least 3)
    floor_s_min: int = 50  # 0-255, learn_floor: pixels this saturated (and V >= 40) vote for the carpet's hue
    floor_run_px: float = 12.0  # px, rays: the body ends along a ray where 60 % of the next this many px are floor-coloured
    edge_saturation: float = 0.8  # 0-1, rays: past that run's start the body goes on until S reaches this share of the carpet's (ray_body)
    gap_px: float = 24.0  # px, rays: a floor-coloured run followed within this many px by floor_run_px of what no view shows floor-coloured lies inside the body
    n_rays: int = 720  # rays from the centre (rays cue)
    vote: float = 0.5  # 0-1: a pixel is the robot's in more than (rays) or at least (thin cue) this share of the views
    thin_max_px: int = 8  # px, thin structures: dark bands at most about twice this wide (black-hat kernel 2 n + 1)
    thin_min_length_px: float = 120.0  # px, thin structures: straight segments at least this long
    join_px: int = 4  # px, still pixels join the mask this far from the rays' and thin cues' pixels (and along the struts' lines)
    close_px: int = 1  # px, holes up to about twice this wide in the mask are closed
    hole_px: int = 400  # px, enclosed holes in the mask up to this area are filled
    shape_vote: float = 0.4  # 0-1, body shape: pixels inside the body along the rays in at least this share of the views ...
    plate_px: float = 30.0  # px, ... or in views whose body ends at most this far beyond the majority's ...
    plate_vote: float = 0.25  # 0-1, ... at least this share of them (and 2 at least) ...
    shape_open_px: int = 15  # px, ... opened by a disc of this radius (narrow parts dropped), the part holding the centre
    hull_open_px: int = 8  # px, body hull: the mask opened by this (rods, struts, cables dropped) gives the body ...
    hull_px: float = 10.0  # px, ... whose convex hull joins the mask up to this far from it (0: no hull) ...
    hull_still: float = 12.0  # grey levels, ... each dent it spans whose median temporal spread is at most this
    max_share: float = 0.25  # 0-1, setup refuses a mask covering more of the image
    centre_radius_px: float = 8.0  # px, setup refuses a mask that leaves this disc around the centre uncovered
    min_inner_share: float = 0.4  # 0-1, setup warns when the inner radius falls below this share of the median body radius
    reach_share: float = 0.6  # 0-1, setup warns when the mask reaches from the centre past this share of the outer radius ...
    reach_deg: float = 10.0  # deg, ... along more than this many degrees of adjacent rays (a hand, an arm, an obstacle that stayed)

    def __post_init__(self) -> None:
        check_positive("duplicate_level", self.duplicate_level)
        check_range("duplicate_share", self.duplicate_share, 0.0, 1.0)
        check_positive("rim_tolerance_px", self.rim_tolerance_px)
        check_positive("core_std", self.core_std)
        check_positive("edge_std", self.edge_std)
        check_count("min_views", self.min_views, 1)
        check_count("floor_s_min", self.floor_s_min, 1)
        check_positive("floor_run_px", self.floor_run_px)
        check_range("edge_saturation", self.edge_saturation, 0.0, 1.0)
        check_range("gap_px", self.gap_px, 0.0, 1e6)
        check_count("n_rays", self.n_rays, 8)
        check_range("vote", self.vote, 0.01, 1.0)
        check_count("thin_max_px", self.thin_max_px, 1)
        check_positive("thin_min_length_px", self.thin_min_length_px)
        check_count("join_px", self.join_px, 0)
        check_count("close_px", self.close_px, 0)
        check_count("hole_px", self.hole_px, 0)
        check_range("shape_vote", self.shape_vote, 0.01, 1.0)
        check_range("plate_px", self.plate_px, 0.0, 1e6)
        check_range("plate_vote", self.plate_vote, 0.0, 1.0)
        check_count("shape_open_px", self.shape_open_px, 0)
        check_count("hull_open_px", self.hull_open_px, 0)
        check_range("hull_px", self.hull_px, 0.0, 1e6)
        check_positive("hull_still", self.hull_still)
        check_range("max_share", self.max_share, 0.0, 1.0)
        check_positive("centre_radius_px", self.centre_radius_px)
        check_range("min_inner_share", self.min_inner_share, 0.0, 1.0)
        check_range("reach_share", self.reach_share, 0.0, 1.0)
        check_range("reach_deg", self.reach_deg, 0.0, 360.0)


def _disc(shape: tuple[int, int], cx: float, cy: float, radius: float) -> NDArray[np.bool_]:
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]]
    return np.hypot(u - cx, v - cy) <= radius


def distinct_views(frames: Sequence[NDArray[np.uint8]], region: NDArray[np.bool_] | None = None,
                   level: float = 15.0, share: float = 0.01) -> NDArray[np.intp]:
    """(K,) for each frame the index of the first frame it is a near-duplicate of (itself when it is
    a new view). Two frames are one view when, after each is divided by its exposure
    (:func:`exposure_gains`) and blurred (sigma 1.5 px: sensor noise and compression averaged
    out), less than ``share`` of the pixels of ``region`` (default: all) differ by more than
    ``level`` grey levels: a robot that moved or turned shifts the world's edges by pixels
    everywhere, noise alone changes a pixel by a few levels."""
    stack = _check_frames(frames)
    sel = np.ones(stack.shape[1:3], bool) if region is None else np.asarray(region, bool)
    gains = exposure_gains(stack, sel)
    grey = [cv2.GaussianBlur(f.astype(np.float32).mean(axis=2) / np.float32(g), (0, 0), 1.5)[sel]
            for f, g in zip(stack, gains)]
    n_sel = max(int(sel.sum()), 1)
    of = np.arange(len(stack))
    kept: list[int] = []
    for i, g in enumerate(grey):
        for j in kept:
            if np.count_nonzero(np.abs(g - grey[j]) > level) < share * n_sel:
                of[i] = j
                break
        else:
            kept.append(i)
    return of


def rim_sessions(frames: Sequence[NDArray[np.uint8]], tolerance_px: float = 6.0
                 ) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """((K, 3) each frame's own rim (cx, cy, radius) px, (K,) its session index): the rim is fitted
    on every frame (:func:`omnilab.camera.fit.detect_rim`, NaN where it fails), and frames whose
    centres lie within ``tolerance_px`` of a session's first frame join it; sessions are numbered
    by size (0 the largest), frames without a rim join session 0."""
    from omnilab.camera.fit import detect_rim

    stack = _check_frames(frames)
    rims = np.full((len(stack), 3), np.nan)
    for i, f in enumerate(stack):
        grey = cv2.cvtColor(f, cv2.COLOR_BGR2GRAY)
        try:
            rims[i] = detect_rim(f, dark_level=float(np.percentile(grey, 3)) + 12.0, close_px=6)
        except ValueError:
            pass
    first: list[int] = []
    raw = np.zeros(len(stack), dtype=np.intp)
    for i in range(len(stack)):
        if not np.isfinite(rims[i]).all():
            raw[i] = -1
            continue
        for k, j in enumerate(first):
            if np.hypot(*(rims[i, :2] - rims[j, :2])) <= tolerance_px:
                raw[i] = k
                break
        else:
            first.append(i)
            raw[i] = len(first) - 1
    sizes = np.bincount(raw[raw >= 0], minlength=max(len(first), 1))
    order = np.argsort(-sizes, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return rims, np.where(raw >= 0, rank[np.maximum(raw, 0)], 0)


@dataclass(frozen=True)
class FloorColour:
    """The carpet's colour as learned from the views (:func:`learn_floor`), in OpenCV's HSV_FULL
    codes (hue 0..255 for 0..360 degrees)."""

    hue: int  # hue code of the carpet
    hue_tol: int  # hue codes either side still counted as carpet
    s_min: int  # 0-255, a floor-coloured pixel is at least this saturated ...
    v_min: int  # 0-255, ... and at least this bright
    v_median: float  # grey levels, the carpet's median V
    share: float  # share of the region's pixels that are floor-coloured

    def mask(self, image_bgr: NDArray[np.uint8], open_px: int = 0) -> NDArray[np.bool_]:
        """(H, W) bool: the floor-coloured pixels of a BGR image; with ``open_px`` > 0, only those
        in floor-coloured patches at least 2 ``open_px`` + 1 px across (a morphological opening:
        the odd carpet-coloured speck of a grey body, a green circuit board's corner, is no floor)."""
        h, s, v = cv2.split(cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV_FULL))
        d = np.abs(((h.astype(np.int16) - self.hue + 128) % 256) - 128)
        m = (d <= self.hue_tol) & (s >= self.s_min) & (v >= self.v_min)
        if open_px > 0:
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * open_px + 1, 2 * open_px + 1))
            m = cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_OPEN, k).astype(bool)
        return m


def learn_floor(views: NDArray[np.uint8], region: NDArray[np.bool_], s_min: int = 50) -> FloorColour | None:
    """The carpet's colour: the peak of the hue histogram (smoothed over 7 codes; then the mean hue
    within 8 codes of it) of the pixels of ``region`` at least
    ``s_min`` saturated and 40 bright, pooled over ``views``; the band around it holds 95 % of those
    pixels within 40 codes of the peak (3 codes more, 6-30 codes); S at least 0.4 of the carpet's
    median S (30 at least), V at least 0.3 of its median V. None when fewer than 15 % of the region's
    pixels are floor-coloured (a grey or patterned floor: the rays cue is then not used)."""
    hsv = np.concatenate([cv2.cvtColor(v, cv2.COLOR_BGR2HSV_FULL)[region] for v in views])
    h, s, v = hsv[:, 0].astype(np.int16), hsv[:, 1], hsv[:, 2]
    sat = (s >= s_min) & (v >= 40)
    if sat.sum() < 100:
        return None
    hist = np.bincount(h[sat], minlength=256).astype(float)
    hist = np.convolve(np.concatenate([hist[-3:], hist, hist[:3]]), np.ones(7) / 7, mode="same")[3:-3]
    peak = int(np.argmax(hist))
    off = ((h[sat] - peak + 128) % 256) - 128
    peak = int(round(peak + float(np.mean(off[np.abs(off) <= 8])))) % 256  # the mean near the smoothed peak
    d = np.abs(((h - peak + 128) % 256) - 128)
    near = sat & (d <= 40)
    tol = int(np.clip(np.percentile(d[near], 95) + 3, 6, 30))
    carpet = sat & (d <= tol)
    fc = FloorColour(peak, tol, int(max(30, 0.4 * np.median(s[carpet]))), int(0.3 * np.median(v[carpet])),
                     float(np.median(v[carpet])), 0.0)
    share = float(np.mean((d <= fc.hue_tol) & (s >= fc.s_min) & (v >= fc.v_min)))
    fc = dataclasses.replace(fc, share=share)
    return fc if share >= 0.15 else None


def learn_colours(views: NDArray[np.uint8], region: NDArray[np.bool_], floor: FloorColour) -> FieldColours:
    """The carpet's and the lines' colours for the calibration file (:class:`FieldColours`): the
    carpet's from ``floor``; the white lines' as the pixels of ``region`` that are at most 60
    saturated and brighter than the carpet's median V by a fifth: S at most their 95th percentile
    (+10, 30-90), V at least their 5th percentile (-10, at least the carpet's median + 10). Without
    such pixels: S <= 60, V >= 1.2 x the carpet's median."""
    hsv = np.concatenate([cv2.cvtColor(v, cv2.COLOR_BGR2HSV_FULL)[region] for v in views])
    s, v = hsv[:, 1], hsv[:, 2]
    white = (s <= 60) & (v >= 1.2 * floor.v_median)
    if white.sum() >= 50:
        s_max = int(np.clip(np.percentile(s[white], 95) + 10, 30, 90))
        v_min = int(max(np.percentile(v[white], 5) - 10, floor.v_median + 10))
    else:
        s_max, v_min = 60, int(min(1.2 * floor.v_median, 255))
    return FieldColours(floor.hue * 360.0 / 256.0, floor.hue_tol * 360.0 / 256.0, int(floor.s_min), int(floor.v_min),
                        float(floor.v_median), s_max, min(v_min, 255))


def setup_levels(views: NDArray[np.uint8], cal: Calibration, mask: NDArray[np.bool_], black_percentile: float = 10.0,
                 floor_percentile: float = 75.0, max_range: float = 4.0) -> tuple[float, float]:
    """(black, floor) grey levels of the setup's light, for the "levels" exposure of the vision stage
    (``SelfMask.black_level``, ``floor_level``): the median over the views of the ``black_percentile``
    of V on the mask shrunk by 3 px (the pixels the vision stage reads, :func:`omnilab.vision.stage.
    body_samples`), and of the ``floor_percentile`` of V on the disc's other pixels from 3 px past the
    mask out to the image radius of ``max_range`` m, each weighted by 1 / radius (as the radial scan
    lines sample them). (0, 0) when either set of pixels is empty."""
    h, w = cal.shape
    inner = cv2.erode(mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))).astype(bool)
    v, u = np.mgrid[0:h, 0:w]
    rad = np.hypot(u - cal.cx, v - cal.cy)
    r_max = min(float(cal.radius_for_floor_distance(max_range)), cal.outer_radius_px)
    near = cv2.dilate(mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))).astype(bool)
    floor = ~near & (rad <= r_max) & (rad >= 1.0)
    if not inner.any() or not floor.any():
        return 0.0, 0.0
    weight = 1.0 / rad[floor]
    blacks, floors = [], []
    for view in views:
        val = view.max(axis=2)
        blacks.append(float(np.percentile(val[inner], black_percentile)))
        fv = val[floor]
        order = np.argsort(fv, kind="stable")
        cw = np.cumsum(weight[order])
        floors.append(float(fv[order][np.searchsorted(cw, cw[-1] * floor_percentile / 100.0)]))
    return float(np.median(blacks)), float(np.median(floors))


def _ray_samples(shape: tuple[int, int], cx: float, cy: float, radius: float, n_rays: int, step: float = 0.5
                 ) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.bool_]]:
    h, w = shape
    a = np.linspace(-np.pi, np.pi, n_rays, endpoint=False)
    r = np.arange(0.0, radius + 1e-9, step)
    u = np.rint(cx + np.cos(a)[:, None] * r[None, :]).astype(np.intp)
    v = np.rint(cy + np.sin(a)[:, None] * r[None, :]).astype(np.intp)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    return r, np.where(inside, v * w + u, 0), inside


def ray_body(views: NDArray[np.uint8], cx: float, cy: float, radius: float, floor: FloorColour,
             run_px: float = 12.0, n_rays: int = 720, vote: float = 0.5, open_px: int = 2,
             edge_saturation: float = 0.8, gap_px: float = 24.0) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """(mask (H, W), ends (V, n_rays) px): per view and ray from (cx, cy), the body is everything up to
    the first floor-coloured pixel from which on at least 60 % of the next ``run_px`` px are
    floor-coloured (a textured carpet with lines is not floor-coloured everywhere; a speck inside the
    body is followed by more body) (``floor``, in patches at least ``2 open_px + 1``
    px across: :meth:`FloorColour.mask`; a ray that never meets one ends at
    ``radius``; samples outside the image count as not floor), and then on through the body's blurred
    edge: up to the first sample (at most ``run_px`` farther) whose saturation reaches
    ``edge_saturation`` of the carpet's along that ray (the mean S of the floor-coloured samples from
    ``run_px`` to 3 ``run_px`` past the run's start, beyond the edge). The edge of a dark or grey body blends into the carpet over a few pixels (the
    mirror's blur, JPEG, a clear plate's haze) whose colour already passes for the carpet's loose
    band but whose saturation is still short of it; 0 ends the body at the run's start. With 3 views
    or more, a run is no floor when at least half of the 2 ``run_px`` past it (the stretch the edge
    takes the carpet's saturation from) is floor-coloured in none of the views: the world changes
    from view to view, so what is never floor-coloured is the robot's own, and a floor-coloured
    patch in front of it (a green circuit board inside the camera ring) lies inside the body; so does
    a run followed, within ``gap_px`` of its start, by ``run_px`` that are floor-coloured in none of
    the views (a window through a plate: the carpet seen through it, the robot's own past it; the
    world beyond the body changes from view to view, so an obstacle behind a strip of carpet does
    not count; 0: not used). A pixel
    belongs to the mask when it lies inside the body along its nearest ray in more than ``vote`` of
    the views (:func:`ray_votes`; with ``vote`` 0.5 a tie is no majority: 2 of 4 views that show an
    obstacle against the body do not make it the body)."""
    shape = views.shape[1:3]
    step = 0.5
    r, flat, inside = _ray_samples(shape, cx, cy, radius, n_rays, step)
    n = max(int(round(run_px / step)), 1)
    ends = np.empty((len(views), n_rays))
    rows = np.arange(n_rays)[:, None]
    fls = [floor.mask(view, open_px).reshape(-1)[flat] & inside for view in views]
    inner = np.zeros((n_rays, r.size - n + 1), bool)  # per ray and start: a floor-coloured patch inside the body
    if len(views) >= 3:
        never = np.concatenate([np.zeros((n_rays, 1), np.int32),
                                np.cumsum(~np.any(fls, axis=0) & inside, axis=1, dtype=np.int32)], axis=1)
        j = np.arange(r.size - n + 1)
        inner = (never[:, np.minimum(j + 3 * n, r.size)] - never[:, np.minimum(j + n, r.size)]) >= n
        if gap_px > 0:  # a whole run_px of the robot's own starting within gap_px of the run: a window
            own = np.concatenate([np.zeros((n_rays, 1), np.int32),
                                  np.cumsum((never[:, n:] - never[:, :-n]) >= n, axis=1, dtype=np.int32)], axis=1)
            g = int(round(gap_px / step))
            inner |= (own[:, np.minimum(j + g + 1, own.shape[1] - 1)] - own[:, j]) > 0
    for k, view in enumerate(views):
        fl = fls[k]
        c = np.concatenate([np.zeros((n_rays, 1), np.int32), np.cumsum(fl, axis=1, dtype=np.int32)], axis=1)
        run = ((c[:, n:] - c[:, :-n]) >= 0.6 * n) & fl[:, : c.shape[1] - n]  # (A, K - n + 1): mostly floor from here
        run &= ~inner
        found = run.any(axis=1)
        j0 = np.argmax(run, axis=1)
        if edge_saturation > 0:
            s = cv2.cvtColor(view, cv2.COLOR_BGR2HSV_FULL)[..., 1].reshape(-1)[flat].astype(np.float32)
            last = r.size - 1
            ahead = np.minimum(j0[:, None] + np.arange(n, 3 * n)[None, :], last)  # the carpet past the edge
            f_ahead = fl[rows, ahead]
            ref = (s[rows, ahead] * f_ahead).sum(axis=1) / np.maximum(f_ahead.sum(axis=1), 1)
            edge = np.minimum(j0[:, None] + np.arange(n + 1)[None, :], last)
            reached = s[rows, edge] >= edge_saturation * ref[:, None]
            j0 = np.minimum(j0 + np.where(reached.any(axis=1), np.argmax(reached, axis=1), n), last)
        ends[k] = np.where(found, r[j0], radius)
    return ray_votes(ends, shape, cx, cy, radius) > vote, ends


@functools.lru_cache(maxsize=2)
def _ray_index(shape: tuple[int, int], cx: float, cy: float, n_rays: int) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """(H, W) each pixel's radius (px) from (cx, cy) and its nearest ray (read-only; worked out once a
    set-up: the rays cue, the body shape's votes and its near votes all read them)."""
    h, w = shape
    v, u = np.mgrid[0:h, 0:w]
    ray = np.rint((np.arctan2(v - cy, u - cx) + np.pi) / (2 * np.pi) * n_rays).astype(np.intp) % n_rays
    rad = np.hypot(u - cx, v - cy)
    rad.setflags(write=False)
    ray.setflags(write=False)
    return rad, ray


def ray_votes(ends: NDArray[np.float64], shape: tuple[int, int], cx: float, cy: float, radius: float
              ) -> NDArray[np.float64]:
    """(H, W) 0-1: the share of the views in which a pixel lies inside the body along its nearest ray
    (``ends`` (V, A) px from :func:`ray_body`, A rays from image angle -pi); 0 beyond ``radius``."""
    rad, ray = _ray_index(tuple(shape), float(cx), float(cy), ends.shape[1])
    votes = (rad[None] < ends[:, ray]).mean(axis=0)
    return np.where(rad <= radius, votes, 0.0)


def near_votes(ends: NDArray[np.float64], shape: tuple[int, int], cx: float, cy: float, radius: float,
               reach_px: float) -> NDArray[np.intp]:
    """(H, W): in how many views a pixel lies inside the body along its nearest ray where that view's body
    ends at most ``reach_px`` beyond the majority's end (the radius out to which more than half of the
    views put the body; ``ends`` as for :func:`ray_votes`). A view whose body goes on far past the
    majority's is seeing an obstacle against the body (the world goes on) and does not count there."""
    n_views = ends.shape[0]
    major = np.sort(ends, axis=0)[::-1][n_views // 2]  # (A,) the end of the strict majority
    near = np.where(ends <= major[None] + reach_px, ends, 0.0)
    rad, ray = _ray_index(tuple(shape), float(cx), float(cy), ends.shape[1])
    count = (rad[None] < near[:, ray]).sum(axis=0)
    return np.where(rad <= radius, count, 0)


def thin_structures(views: NDArray[np.uint8], region: NDArray[np.bool_], centre: tuple[float, float], floor_v: float,
                    max_px: int = 8,
                    min_length_px: float = 120.0, vote: float = 0.5) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """((H, W) bool rods and struts, (H, W) bool the segments' bands): straight dark bands narrower than about ``2 max_px`` px: per
    view, V's morphological black-hat (a closing with a (2 max_px + 1) px disc, less V) at least
    0.25 of the floor's brightness ``floor_v``, on pixels darker than 0.6 of it, in at least
    ``vote`` of the views and inside ``region``; of those, the pixels within ``max_px`` of a
    straight segment at least ``min_length_px`` long through them (probabilistic Hough transform,
    gaps up to ``max_px``; within the band's own mean width plus 2 px of it, so that dark world
    beside a strut stays out) whose radius from ``centre`` (cx, cy) changes along it by more than
    ``2.5 max_px``: a rod (radial) or a strut (tangential) is straight and long, the dark band where
    the floor meets the walls is a ring around the centre, and a chord that stays inside a band at
    most ``2 max_px`` wide changes its radius by less. The bands are the segments' lines drawn ``2 max_px + 1``
    wide across the whole image (the strut goes on where it crosses something as dark as itself)."""
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * max_px + 1, 2 * max_px + 1))
    count = np.zeros(views.shape[1:3], np.int32)
    for view in views:
        val = view.max(axis=2)
        hat = cv2.morphologyEx(val, cv2.MORPH_BLACKHAT, k)
        count += (hat >= 0.5 * floor_v) & (val <= 0.5 * floor_v)
    thin = (count >= vote * len(views)) & region
    segs = cv2.HoughLinesP(thin.astype(np.uint8), 1, np.pi / 720, int(min_length_px / 2),
                           minLineLength=float(min_length_px), maxLineGap=float(max_px))
    near = np.zeros(thin.shape, np.uint8)
    bands = np.zeros(thin.shape, np.uint8)
    cx, cy = centre
    for x0, y0, x1, y1 in (segs.reshape(-1, 4) if segs is not None else ()):
        t = np.linspace(0.0, 1.0, 32)
        rad = np.hypot(x0 + t * (x1 - x0) - cx, y0 + t * (y1 - y0) - cy)
        if rad.max() - rad.min() <= 2.5 * max_px:  # a chord of a ring around the centre
            continue
        band = np.zeros(thin.shape, np.uint8)
        cv2.line(band, (int(x0), int(y0)), (int(x1), int(y1)), 1, thickness=2 * max_px + 1)
        d = np.array([x1 - x0, y1 - y0], float) / max(float(np.hypot(x1 - x0, y1 - y0)), 1.0)
        far = 2.0 * max(thin.shape)  # the band: the segment's whole line (a strut is straight across the disc)
        cv2.line(bands, (int(x0 - far * d[0]), int(y0 - far * d[1])), (int(x1 + far * d[0]), int(y1 + far * d[1])), 1,
                 thickness=2 * max_px + 1)
        width = np.count_nonzero(thin & band.astype(bool)) / max(float(np.hypot(x1 - x0, y1 - y0)), 1.0)
        cv2.line(near, (int(x0), int(y0)), (int(x1), int(y1)), 1, thickness=int(np.clip(np.ceil(width) + 2, 3, 2 * max_px + 1)))
    return thin & near.astype(bool), bands.astype(bool) & region


def body_hull(mask: NDArray[np.bool_], centre: tuple[float, float], open_px: int = 8, reach_px: float = 10.0,
              spread: NDArray[np.float32] | None = None, still_level: float = np.inf) -> NDArray[np.bool_]:
    """(H, W) bool: the body and the dents of its convex hull, up to ``reach_px`` from it, that stay put.

    The body is the component of ``mask`` opened by a (2 ``open_px`` + 1) px disc (rods, struts and
    cables thinner than that dropped) that holds ``centre`` (cx, cy) (else the largest), with the
    mask's pixels within ``open_px // 2 + 1`` px of it back (the corners the opening rounds off: up
    to 0.42 ``open_px`` from a right angle's tip); empty when the opened mask is. A camera ring and
    the plate it sits on are convex, but where the plate is clear the carpet shows through it and the
    rays cue stops at the ring: the hull spans that dent. Only its pixels within ``reach_px`` of the
    body are taken (not the triangle between a wide body and a mount far out), and, with ``spread``
    ((H, W) the temporal spread, :func:`temporal_spread`), only the dents (4-connected pieces) whose
    median spread is at most ``still_level``: the carpet seen through a plate over the robot's own
    patch of floor stays put, a dent of the world that obstacles and lines move through does not."""
    from scipy import ndimage

    m = np.asarray(mask, bool).astype(np.uint8)
    out = np.zeros(m.shape, bool)
    if open_px > 0:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * open_px + 1,) * 2))
    n, labels = cv2.connectedComponents(m, connectivity=8)
    if n < 2 or reach_px <= 0:
        return out
    h, w = m.shape
    k = int(labels[int(np.clip(round(centre[1]), 0, h - 1)), int(np.clip(round(centre[0]), 0, w - 1))])
    if k == 0:  # the centre is off the opened mask: the largest component
        k = 1 + int(np.argmax(np.bincount(labels.reshape(-1), minlength=n)[1:]))
    body = (labels == k).astype(np.uint8)
    g = open_px // 2 + 1
    body = cv2.dilate(body, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * g + 1,) * 2)) & np.asarray(mask, np.uint8)
    hull = np.zeros(m.shape, np.uint8)
    cv2.fillPoly(hull, [cv2.convexHull(cv2.findNonZero(body))], 1)
    dent = (hull > 0) & (body == 0) & (cv2.distanceTransform(1 - body, cv2.DIST_L2, 5) <= reach_px)
    if spread is not None and dent.any():
        n, labels = cv2.connectedComponents(dent.astype(np.uint8), connectivity=4)
        med = np.concatenate([[np.inf], ndimage.median(spread, labels, np.arange(1, n))])
        dent &= med[labels] <= still_level
    return (body > 0) | dent


def body_shape(cand: NDArray[np.bool_], centre: tuple[float, float], open_px: int) -> NDArray[np.bool_]:
    """(H, W) bool: the component of ``cand`` opened by a (2 ``open_px`` + 1) px disc (parts narrower
    than that dropped) that holds ``centre`` (cx, cy); empty when the centre is off the opened mask."""
    m = np.asarray(cand, np.uint8)
    if open_px > 0:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * open_px + 1,) * 2))
    n, labels = cv2.connectedComponents(m, connectivity=8)
    h, w = m.shape
    k = int(labels[int(np.clip(round(centre[1]), 0, h - 1)), int(np.clip(round(centre[0]), 0, w - 1))])
    return labels == k if k else np.zeros(m.shape, bool)


def _fill_holes(mask: NDArray[np.bool_], max_area: int) -> NDArray[np.bool_]:
    if max_area <= 0:
        return mask
    n, labels, stats, _ = cv2.connectedComponentsWithStats((~mask).astype(np.uint8), connectivity=4)
    h, w = mask.shape
    x, y, bw, bh = (stats[:, i] for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
    border = (x == 0) | (y == 0) | (x + bw == w) | (y + bh == h)
    hole = (stats[:, cv2.CC_STAT_AREA] <= max_area) & ~border
    hole[0] = False  # label 0: the mask itself
    return mask | hole[labels]


@dataclass(frozen=True, eq=False)
class MaskCues:
    """What each cue of :func:`mask_cues` found ((H, W) bool masks) and their union."""

    views: NDArray[np.intp]  # (K,) the frames' near-duplicate index (distinct_views)
    floor: FloorColour | None  # the carpet's colour; None: not found (no rays cue)
    rays: NDArray[np.bool_]  # the body found along rays
    thin: NDArray[np.bool_]  # rods and struts
    shape: NDArray[np.bool_]  # what the body shape added (body_shape: wide parts a minority of the views found)
    still: NDArray[np.bool_] | None  # stillness (None: fewer than 3 distinct views)
    still_kept: NDArray[np.bool_]  # the still pixels joined in (touching the others, not floor-coloured)
    hull: NDArray[np.bool_]  # what the body's convex hull added (body_hull: a clear plate's dents)
    mask: NDArray[np.bool_]  # the union, closed and with small holes filled, inside the disc

    @property
    def n_views(self) -> int:
        return int(np.unique(self.views).size)

    def report(self) -> list[str]:
        """One line per cue: what it found."""
        dup = [f"{i}={j}" for i, j in enumerate(self.views) if i != j]
        lines = [f"views: {self.n_views} distinct of {self.views.size} frames"
                 + (f" (near-duplicates: {', '.join(dup)})" if dup else "")]
        if self.floor is None:
            lines.append("floor colour: not found (fewer than 15 % of the disc one saturated colour): rays cue not used")
        else:
            f = self.floor
            lines.append(f"floor colour: hue {f.hue * 360 / 256:.0f} +- {f.hue_tol * 360 / 256:.0f} deg, S >= {f.s_min}, "
                         f"V >= {f.v_min} (median V {f.v_median:.0f}), {f.share:.0%} of the disc")
        lines.append(f"rays (centre out to the first floor-coloured run): {int(self.rays.sum())} px")
        lines.append(f"thin structures (rods, struts): {int(self.thin.sum())} px")
        lines.append(f"body shape (wide parts of the body in a minority of views): {int(self.shape.sum())} px added")
        if self.still is None:
            lines.append("stillness: not used (fewer than 3 distinct views)")
        else:
            lines.append(f"stillness: {int(self.still.sum())} px still, {int(self.still_kept.sum())} px joined "
                         "(beside the body or along the mount)")
        lines.append(f"body hull (dents of a clear plate spanned): {int(self.hull.sum())} px added")
        lines.append(f"mask: {int(self.mask.sum())} px, {self.mask.mean():.1%} of the image")
        return lines


def mask_cues(frames: Sequence[NDArray[np.uint8]], cal: Calibration, options: MaskOptions = MaskOptions()) -> MaskCues:
    """The self-mask of ``frames`` (one session) by all cues (module docstring), inside the mirror disc
    of ``cal`` (centre and ``outer_radius_px``)."""
    stack = _check_frames(frames)
    cal.check_image(stack[0])
    o = options
    disc = _disc(cal.shape, cal.cx, cal.cy, cal.outer_radius_px)
    of = distinct_views(stack, disc, o.duplicate_level, o.duplicate_share)
    views = stack[np.unique(of)]
    floor = learn_floor(views, disc, o.floor_s_min)
    if floor is not None:
        rays, ends = ray_body(views, cal.cx, cal.cy, cal.outer_radius_px, floor, o.floor_run_px, o.n_rays, o.vote,
                              edge_saturation=o.edge_saturation, gap_px=o.gap_px)
        cand = ray_votes(ends, cal.shape, cal.cx, cal.cy, cal.outer_radius_px) >= o.shape_vote
        loads = near_votes(ends, cal.shape, cal.cx, cal.cy, cal.outer_radius_px, o.plate_px)
        cand |= loads >= max(2.0, o.plate_vote * len(views))
        shape = body_shape(cand, (cal.cx, cal.cy), o.shape_open_px) & ~rays
        floor_v = floor.v_median
        floor_any = np.mean([floor.mask(v) for v in views], axis=0) >= 0.5
    else:
        rays = shape = np.zeros(cal.shape, bool)
        floor_v = float(np.median(views.max(axis=3)[:, disc]))
        floor_any = np.zeros(cal.shape, bool)
    thin, bands = thin_structures(views, disc, (cal.cx, cal.cy), floor_v, o.thin_max_px, o.thin_min_length_px, o.vote)
    still = spread = None
    still_kept = hull = np.zeros(cal.shape, bool)
    if len(views) >= 3:  # what clearly moves is no rod or strut (a dark band of the world beside one)
        spread = temporal_spread(views, disc)
        thin &= spread <= 2.0 * o.edge_std
    found = rays | thin
    if len(views) >= 3:
        still = mask_from_frames(views, cal, core_std=o.core_std, edge_std=o.edge_std)
        # Still pixels join only near what the other cues found (the body's edge, the mount's fringe)
        # and, if dark, along the rods' and struts' lines or connected to them through dark still
        # pixels (a strut across a dark part of the world): a still patch of floor elsewhere (a uniform carpet,
        # too few views) is not the robot. Floor-coloured ones only right at that edge.
        k = 2 * o.join_px + 1
        near = cv2.dilate(found.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)
        edge = cv2.dilate(found.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        dark = np.median(views.max(axis=3), axis=0) <= 0.6 * floor_v
        n, labels = cv2.connectedComponents((still & dark).astype(np.uint8), connectivity=8)
        touch = np.zeros(n, bool)
        touch[np.unique(labels[near & still & dark])] = True
        touch[0] = False
        still_kept = still & (near | (dark & (bands | touch[labels]))) & (~floor_any | edge)
    mask = found | still_kept | shape
    if o.close_px > 0:
        kc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * o.close_px + 1, 2 * o.close_px + 1))
        mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, kc).astype(bool)
    if spread is not None:  # the body's hull, its dents that stay put (a clear plate): needs the stillness
        hull = body_hull(mask, (cal.cx, cal.cy), o.hull_open_px, o.hull_px, spread, o.hull_still) & ~mask
    mask = _fill_holes(mask | hull, o.hole_px) & disc
    return MaskCues(of, floor, rays, thin, shape, still, still_kept, hull, mask)


# -- setup ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class MaskEdit:
    """Hand edits applied to the cues' mask before the checks (``omnilab camera setup --grow/--shrink/
    --add-polygon/--remove-polygon``, notebook 01): grow by ``grow_px``, then shrink by ``shrink_px``
    (elliptical kernels), then the polygons ((K, 2) (u, v) px) set and cleared."""

    grow_px: int = 0  # px
    shrink_px: int = 0  # px
    add: tuple[Polygon, ...] = ()
    remove: tuple[Polygon, ...] = ()

    def apply(self, mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
        m = np.asarray(mask, bool)
        for px, op in ((self.grow_px, cv2.dilate), (self.shrink_px, cv2.erode)):
            if px < 0:
                raise ValueError(f"grow and shrink must be >= 0 px, got {px}")
            if px > 0:
                k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))
                m = op(m.astype(np.uint8), k).astype(bool)
        return edit_mask(m, self.add, self.remove)


@dataclass(frozen=True, eq=False)
class CameraSetup:
    """What :func:`setup_camera` found, and what it makes of it.

    ``problems`` are reasons to refuse the mask (``omnilab camera setup`` writes nothing then,
    unless forced); ``warnings`` are reasons to look at it before driving. Both are sentences
    that name what was found."""

    calibration: Calibration  # the new calibration, self-mask embedded
    rim: tuple[float, float, float]  # (cx, cy, radius) px of the mirror rim
    mask: NDArray[np.bool_]  # (H, W) the self-mask (after the edits)
    spread: NDArray[np.float32]  # (H, W) grey levels, the session's temporal spread
    cues: MaskCues  # what each cue found
    sessions: NDArray[np.intp]  # (K,) each frame's recording session (0: the one set up)
    frame_rims: NDArray[np.float64]  # (K, 3) each frame's own rim (cx, cy, radius) px
    problems: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """No reason to refuse the mask."""
        return not self.problems

    def summary(self) -> str:
        c = self.calibration
        return (f"rim centre ({self.rim[0]:.1f}, {self.rim[1]:.1f}) px, radius {self.rim[2]:.1f} px; "
                f"outer_radius_px {c.outer_radius_px:.1f}, inner_radius_px {c.inner_radius_px:.1f}; "
                f"self-mask {self.mask.mean():.1%} of the image ({int(self.mask.sum())} px)")

    def report(self) -> list[str]:
        """The cues' lines, then the problems (REFUSED) and warnings (WARNING), one a line."""
        return (self.cues.report() + [f"REFUSED: {p}" for p in self.problems]
                + [f"WARNING: {w}" for w in self.warnings])


def _frame_list(idx: NDArray[np.intp]) -> str:
    return ", ".join(str(int(i)) for i in idx)


def check_mask(mask: NDArray[np.bool_], cal: Calibration, ends: NDArray[np.float64], options: MaskOptions = MaskOptions()
               ) -> tuple[list[str], list[str]]:
    """(problems, warnings) of a self-mask for the calibration ``cal`` (centre, radii); ``ends`` (A,)
    px, the radius where the body ends along each of A rays (:func:`body_end_radius`). Refused: an
    empty mask, one covering more than ``max_share`` of the image, one leaving more than 10 % of
    the centre region (``centre_radius_px``) uncovered. Warned: the body ending along some ray at
    less than ``min_inner_share`` of its median edge radius (the inner radius collapses there); the
    mask reaching from the centre past ``reach_share`` of the outer radius along more than
    ``reach_deg`` of adjacent rays (a rod is a degree or two wide: something wide that stays put
    against the camera in every frame, a hand holding it, or an obstacle the robot stayed beside)."""
    problems, warnings = [], []
    share = float(mask.mean())
    if not mask.any():
        problems.append("the self-mask is empty: no cue found the robot (are these frames of this camera, "
                        "is the rim found?)")
    elif share > options.max_share:
        problems.append(f"the self-mask covers {share:.0%} of the image, more than max_share {options.max_share:.0%}: "
                        "floor was taken for the robot (too few distinct views, a uniform carpet?)")
    centre = _disc(cal.shape, cal.cx, cal.cy, options.centre_radius_px)
    covered = float(mask[centre].mean()) if centre.any() else 1.0
    if mask.any() and covered < 0.9:
        problems.append(f"the self-mask leaves {1 - covered:.0%} of the centre region (radius "
                        f"{options.centre_radius_px:g} px around ({cal.cx:.0f}, {cal.cy:.0f})) uncovered: the robot's "
                        "body is not found where the mirror sees it, or the centre is wrong")
    if mask.any() and ends.size:
        med = float(np.median(ends))
        lo = int(np.argmin(ends))
        if ends[lo] < options.min_inner_share * med:
            a = np.degrees(-np.pi + 2 * np.pi * lo / ends.size)
            warnings.append(f"the inner radius collapses to {max(ends[lo] - 1, 3):.0f} px (the body ends at "
                            f"{ends[lo]:.0f} px along the ray at image angle {a:.0f} deg, its median edge is at "
                            f"{med:.0f} px): a gap in the mask, or the body is much closer to the centre there")
        far = ends > options.reach_share * cal.outer_radius_px
        best, best_at = (ends.size, 0) if far.all() else (0, 0)
        if far.any() and not far.all():
            start = int(np.argmin(far))  # a ray inside the body's reach: runs of far rays start after it
            run = 0
            for k in range(1, ends.size + 1):
                i = (start + k) % ends.size
                run = run + 1 if far[i] else 0
                if run > best:
                    best, best_at = run, i - run + 1
        if best:
            width = 360.0 * best / ends.size
            if width > options.reach_deg:
                a0 = np.degrees(-np.pi + 2 * np.pi * (best_at % ends.size) / ends.size)
                warnings.append(f"the mask reaches from the centre past {options.reach_share:.0%} of the outer radius "
                                f"along {width:.0f} deg of rays (from image angle {(a0 + 180) % 360 - 180:.0f} deg): "
                                "something wide stays against the body in every frame (a hand holding the camera, "
                                "an obstacle the robot stood beside in too many frames); look at the mask")
    return problems, warnings


def setup_camera(frames: Sequence[NDArray[np.uint8]], cal: Calibration, rim_margin_px: float = 3.0,
                 options: MaskOptions = MaskOptions(), edit: MaskEdit = MaskEdit(), keep_rim: bool = False
                 ) -> CameraSetup:
    """Sessions -> rim -> centre -> self-mask -> checks from a few frames of a new camera (``cal``:
    its calibration so far: mirror, focal length, front angle; the image size must match the frames).

    Each frame's rim is fitted (:func:`rim_sessions`); the frames of the largest session (rim centres
    within ``rim_tolerance_px``, at least 3) are used, the others named in a warning. The rim is fitted again on
    those frames' per-pixel median (:func:`omnilab.camera.fit.detect_rim`, bright = above the darkest
    pixels' level, struts bridged; the edge points on the image border are left out, so a mirror
    disc overflowing the frame is fitted on the arcs inside it); the centre (cx, cy) becomes the
    rim's centre and the outer radius the rim's radius less ``rim_margin_px``. The self-mask comes
    from :func:`mask_cues`, then ``edit``; the inner radius becomes the smallest radius at which the
    body ends along any ray (less a pixel), so that every scan line starts inside the body and is cut
    by the mask where the body really ends. The checks (:func:`check_mask`, distinct views, sessions,
    the cues' agreement) fill ``problems`` and ``warnings``; nothing is raised for an implausible
    mask (the caller decides), only for frames that cannot be a camera's (fewer than 3, mixed
    sizes, not BGR uint8). When no session has 3 frames, the per-frame rim fits are what disagree
    (a rim the fit cannot find: bright surroundings beyond the mirror, its edge hidden; or a camera
    held by hand): the mask is refused (computed on all frames and the median's rim, for ``--force``).
    ``keep_rim``: the rim is not fitted; ``cal``'s centre and outer radius are kept (a rim judged by
    hand) and the frames are taken as one session (not checked).
    """
    from omnilab.camera.fit import detect_rim

    stack = _check_frames(frames)
    cal.check_image(stack[0])
    warnings: list[str] = []
    problems: list[str] = []
    if keep_rim:
        rims, sessions = np.full((len(stack), 3), np.nan), np.zeros(len(stack), dtype=np.intp)
    else:
        rims, sessions = rim_sessions(stack, options.rim_tolerance_px)
    if not keep_rim and np.count_nonzero(sessions == 0) < 3:  # no 3 frames agree: the rim fits, not the sessions
        problems.append("the mirror rim fitted on each frame disagrees from frame to frame (centres "
                        + ", ".join(f"({c[0]:.0f}, {c[1]:.0f})" for c in rims[:, :2]) + " px, radii "
                        + ", ".join(f"{c[2]:.0f}" for c in rims) + " px): the rim is not found (bright surroundings "
                        "beyond the mirror, its edge hidden or glued) or the camera moves against the mirror "
                        "(held by hand); one calibration needs frames of one fixed mounting. Judge the rim on a "
                        "frame, give it in the calibration (cx, cy, outer_radius_px) and set up with --keep-rim, or "
                        "take the frames with the camera fixed on the robot")
        sessions = np.zeros(len(stack), dtype=np.intp)
    if sessions.max() > 0:
        parts = []
        for k in range(int(sessions.max()) + 1):
            idx = np.flatnonzero(sessions == k)
            c = np.nanmedian(rims[idx, :2], axis=0)
            parts.append(f"session {k + 1}: frames {_frame_list(idx)} (rim centre ({c[0]:.0f}, {c[1]:.0f}) px)")
        warnings.append("the frames come from more than one recording session (rim centres more than "
                        f"{options.rim_tolerance_px:g} px apart): {'; '.join(parts)}. One calibration belongs to one "
                        "session: this one is set up on session 1 alone; set up the others from their own frames")
    stack = stack[sessions == 0]
    if keep_rim:
        cx, cy, r = cal.cx, cal.cy, cal.outer_radius_px + rim_margin_px
    else:
        median = np.median(stack, axis=0).astype(np.uint8)
        grey = cv2.cvtColor(median, cv2.COLOR_BGR2GRAY)
        dark = float(np.percentile(grey, 3)) + 12.0  # just above the dark outside of the mirror
        cx, cy, r = detect_rim(median, dark_level=dark, close_px=6)
    h, w = cal.shape
    new = dataclasses.replace(cal, cx=float(np.clip(cx, 0, w - 1)), cy=float(np.clip(cy, 0, h - 1)),
                              outer_radius_px=float(r - rim_margin_px), self_mask=None,
                              inner_radius_px=min(cal.inner_radius_px, float(r - rim_margin_px) - 1.0))
    cues = mask_cues(stack, new, options)
    mask = edit.apply(cues.mask) & _disc(cal.shape, new.cx, new.cy, new.outer_radius_px)
    ends = body_end_radius(mask, new.cx, new.cy, np.linspace(-np.pi, np.pi, 720, endpoint=False), new.outer_radius_px)
    probs, warn = check_mask(mask, new, ends, options)
    problems += probs
    warnings += warn
    if cues.n_views < options.min_views:
        warnings.append(f"only {cues.n_views} distinct views among {len(stack)} frames (min_views {options.min_views}): "
                        "the stillness cue is weak or unused; take frames at more places and headings")
    if cues.still is not None and cues.rays.any():
        agree = float((cues.still & cues.rays).sum() / cues.rays.sum())
        if agree < 0.5:
            warnings.append(f"the cues disagree: the still pixels cover only {agree:.0%} of the body found along "
                            "the rays (a moving part of the robot, or auto exposure changing the body's "
                            "brightness); look at the mask")
    inner = float(max(min(ends.min() - 1.0, new.horizon_radius_px - 2.0), 3.0)) if mask.any() else new.inner_radius_px
    colours = None
    if cues.floor is not None:  # the carpet's and the lines' colours, for obstacle_class "not_floor"
        disc = _disc(cal.shape, new.cx, new.cy, new.outer_radius_px) & ~mask
        colours = learn_colours(stack[np.unique(cues.views)], disc, cues.floor)
    else:
        warnings.append("no carpet colour found: the calibration carries no field colours (obstacle_class "
                        "'not_floor' cannot be used with it)")
    new = dataclasses.replace(new, inner_radius_px=inner, colours=colours).with_self_mask(mask if mask.any() else None)
    if new.self_mask is not None:  # the light at setup, for the vision stage's "levels" black level
        black, floor = setup_levels(stack[np.unique(cues.views)], new, mask)
        if floor > black > 0:
            new = new.with_self_mask(dataclasses.replace(new.self_mask, black_level=round(black, 1),
                                                         floor_level=round(floor, 1)))
    spread = temporal_spread(stack, _disc(cal.shape, new.cx, new.cy, new.outer_radius_px))
    return CameraSetup(new, (cx, cy, r), mask, spread, cues, sessions, rims, tuple(problems), tuple(warnings))
