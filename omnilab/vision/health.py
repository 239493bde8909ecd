"""Frame health: is this camera frame fit to drive on? One mechanism for every frame source.

A frame that cannot be seen in must stop the base, whatever the planner would make of it: an
all-white or uniform grey frame has no black pixels, so the vision stage would see "nothing"
and a planner would drive full speed ahead. Two kinds of check:

- **Image checks** (pure functions of one frame, :func:`check_pixels` / :func:`check_image`):
  too dark (most of the floor region at or below ``dark_level``: lens cap, lights off), washed
  out (most of it near white and unsaturated: the sensor saturates), uniform (no contrast over
  the whole frame: a dead sensor, a grey test frame). The vision stage runs them on the pixels
  it reads anyway (the scan-line pixels, and a coarse grid of the frame for the contrast), so
  they cost a few microseconds.
- **Stream checks** (:class:`FrameWatch`, a little state): frozen (the same pixels for
  ``frozen_frames`` frames in a row: a camera driver re-delivering its last buffer; real sensors
  always have noise, so two real frames are never identical) and stale (the frame is older than
  ``max_age`` s when its command would be computed: a stalled capture or a loop running late).

:class:`~omnilab.pipeline.Pipeline` holds one :class:`FrameWatch` and gives a stop command with
the reason (``PipelineResult.problem``) on any failed check; the robot link reads the same
:class:`HealthParams`.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from omnilab.params import Params, ParamsError, check_nonnegative, check_range
from omnilab.vision.kernels import grid_contrast


@dataclass(frozen=True)
class HealthParams(Params):
    """Limits of a healthy frame."""

    dark_level: int = 70  # grey level 0-255: a pixel is dark when V = max(B, G, R) <= this
    max_dark_fraction: float = 0.9  # 0-1: more of the floor region dark -> "too dark"
    bright_level: int = 240  # grey level 0-255: washed out when V >= this ...
    bright_s_max: int = 40  # 0-255: ... and S <= this (near white)
    max_bright_fraction: float = 0.6  # 0-1: more of the floor region washed out -> "too bright"
    min_contrast: float = 1.0  # grey levels: std of the frame's grey level below this -> "uniform"
    contrast_step: int = 8  # px, grid step of the pixels the contrast is measured on
    frozen_frames: int = 5  # frames: this many identical frames in a row -> "frozen"; 0 = off
    max_age: float = 0.5  # s, a frame older than this when planned on -> "stale"; 0 = off
    carry_verdict: bool = True  # a tick that re-plans on an earlier frame carries that frame's whole verdict (False: only its frozen and stale checks, as runs before this field did)

    def __post_init__(self) -> None:
        for name in ("dark_level", "bright_level", "bright_s_max"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise ParamsError(f"{name} must be an integer grey level, got {v!r}")
            check_range(name, v, 0, 255)
        check_range("max_dark_fraction", self.max_dark_fraction, 0.0, 1.0)
        check_range("max_bright_fraction", self.max_bright_fraction, 0.0, 1.0)
        check_nonnegative("min_contrast", self.min_contrast)
        for name, lo in (("contrast_step", 1), ("frozen_frames", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ParamsError(f"{name} must be an integer >= {lo}, got {v!r}")
        if self.frozen_frames == 1:
            raise ParamsError("frozen_frames must be 0 (off) or >= 2 (a frame is always identical to itself)")
        check_nonnegative("max_age", self.max_age)
        if not isinstance(self.carry_verdict, bool):
            raise ParamsError(f"carry_verdict must be true or false, got {self.carry_verdict!r}")


@dataclass(frozen=True)
class HealthCheck:
    """The image checks' verdict on one frame, with the measured figures."""

    ok: bool
    problem: str  # "" when ok, else why the frame must not be driven on
    dark_fraction: float  # share of the floor-region pixels that are dark
    bright_fraction: float  # share that are washed out
    contrast: float  # grey levels, std of the grey level over the frame's grid


def contrast_of(image_bgr: NDArray[np.uint8], step: int = 8) -> float:
    """Std (grey levels) of the grey level over every ``step``-th pixel of the frame, the
    largest of the three channels' (a uniform frame of any colour gives ~0). Compiled
    (:func:`omnilab.vision.kernels.grid_contrast`): the grid is read where it lies, and the std is
    formed from exact integer sums as OpenCV's ``meanStdDev`` forms it."""
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.dtype != np.uint8 or image_bgr.size == 0:
        raise ValueError(f"contrast_of needs an (H, W, 3) uint8 image, got {image_bgr.dtype} {image_bgr.shape}")
    return float(grid_contrast(image_bgr, int(step)))


def check_pixels(v: NDArray[np.uint8], s: NDArray[np.uint8], contrast: float,
                 params: HealthParams = HealthParams()) -> HealthCheck:
    """The image checks on the floor region's pixels ``v`` (V = max(B, G, R)) and ``s``
    (HSV saturation), any shape, and the frame's ``contrast`` (:func:`contrast_of`)."""
    p = params
    return check_counts(int(v.size), int(np.count_nonzero(v <= p.dark_level)),
                        int(np.count_nonzero((v >= p.bright_level) & (s <= p.bright_s_max))), contrast, p)


def check_counts(n_pixels: int, n_dark: int, n_bright: int, contrast: float,
                 params: HealthParams = HealthParams()) -> HealthCheck:
    """The image checks from counts over the floor region's ``n_pixels`` pixels: ``n_dark`` with
    V <= ``dark_level``, ``n_bright`` with V >= ``bright_level`` and S <= ``bright_s_max``, and the
    frame's ``contrast`` (:func:`contrast_of`)."""
    p = params
    n = max(int(n_pixels), 1)
    dark = float(n_dark) / n
    bright = float(n_bright) / n
    problem = ""
    if dark > p.max_dark_fraction:
        problem = (f"frame too dark: {dark:.0%} of the floor region is dark (> max_dark_fraction "
                   f"{p.max_dark_fraction:.0%}); camera covered or unlit?")
    elif bright > p.max_bright_fraction:
        problem = (f"frame washed out: {bright:.0%} of the floor region is near white (> "
                   f"max_bright_fraction {p.max_bright_fraction:.0%}); exposure too long or light into the lens?")
    elif contrast < p.min_contrast:
        problem = (f"frame uniform: grey-level std {contrast:.1f} < min_contrast {p.min_contrast:g}; "
                   "a dead sensor or a test pattern?")
    return HealthCheck(not problem, problem, dark, bright, contrast)


def check_image(image_bgr: NDArray[np.uint8], params: HealthParams = HealthParams(),
                region: NDArray[np.bool_] | None = None) -> HealthCheck:
    """The image checks on a whole BGR frame; ``region`` (H, W) bool marks the floor region
    (default: the whole frame)."""
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV_FULL)
    s, v = hsv[..., 1], hsv[..., 2]
    if region is not None:
        s, v = s[region], v[region]
    return check_pixels(v, s, contrast_of(image_bgr, params.contrast_step), params)


def frame_digest(image: NDArray) -> bytes:
    """A cheap digest of a frame's pixels: the CRC-32 of every 8th row, in full (about 0.1 ms
    for 659 x 493). Equal frames give equal digests; two frames of a real camera differ in
    every row (sensor noise), so equal digests mean a re-delivered frame."""
    a = np.asarray(image)
    rows = np.ascontiguousarray(a[::8])
    return zlib.crc32(rows).to_bytes(4, "little") + int(a.size).to_bytes(8, "little")


class FrameWatch:
    """The stream checks: frozen and stale frames (one watch per frame stream)."""

    def __init__(self, params: HealthParams = HealthParams()) -> None:
        if not isinstance(params, HealthParams):
            raise TypeError(f"params must be HealthParams, got {type(params).__name__}")
        self.params = params
        self.reset()

    def reset(self) -> None:
        self._last: bytes | None = None
        self.repeats = 0  # frames in a row identical to the one before (0 = this one is new)

    def frozen(self, digest: bytes | None) -> str:
        """Record one frame (``digest`` from :func:`frame_digest`, None for a frame that is not
        an image); "" when it is not one of ``frozen_frames`` identical frames in a row, else the
        problem."""
        p = self.params
        if digest is not None:
            self.repeats = self.repeats + 1 if digest == self._last else 0
            self._last = digest
        if p.frozen_frames and self.repeats + 1 >= p.frozen_frames:
            return (f"frames frozen: {self.repeats + 1} identical frames in a row (frozen_frames "
                    f"{p.frozen_frames}); the camera stopped delivering new images")
        return ""

    def stale(self, age: float) -> str:
        """"" when a frame ``age`` s old (now - its capture time, on one clock) may be planned
        on, else the problem."""
        p = self.params
        if p.max_age > 0 and (not math.isfinite(age) or age > p.max_age):
            return (f"frame stale: captured {age:.3f} s ago (> max_age {p.max_age:g} s); "
                    "capture stalled or the loop runs late")
        return ""

    def update(self, digest: bytes | None, capture_time: float, now: float | None = None) -> str:
        """Both checks on one frame captured at ``capture_time`` s and planned on at ``now`` s
        (the same clock; None: age not checked). Returns "" when healthy, else the problem."""
        problem = self.frozen(digest)
        if problem or now is None:
            return problem
        return self.stale(float(now) - float(capture_time))


# The kinds of reason a tick does not drive, by the start of the problem's text (the rest of
# the text says the figures); anything else the vision stage refuses is "unusable".
_KINDS = (("frame too dark", "dark"), ("frame washed out", "washed out"), ("frame uniform", "uniform"),
          ("frames frozen", "frozen"), ("frame stale", "stale"))


def problem_kind(problem: str) -> str:
    """The short kind of a frame problem: "dark", "washed out", "uniform", "frozen", "stale" or
    "unusable" (another refusal of the vision stage, e.g. a self-mask that leaves it blind); ""
    for no problem."""
    if not problem:
        return ""
    for prefix, kind in _KINDS:
        if problem.startswith(prefix):
            return kind
    return "unusable"
