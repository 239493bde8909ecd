"""The ``Scan``: what every planner sees, whatever produced it.

A scan is N radial scan lines around the robot (the paper's Fig. 17/18 "scan lines"): for each
line its angle in the robot frame (rad, index 0 at the front, counter-clockwise), the floor
distance (m) to the first obstacle along it and the distance to the first red boundary line.
``inf`` means nothing was seen along that line within ``max_range``. The vision stage, the
simulator's exact ray cast and recorded runs all produce this one type, so the planners never
know where a scan came from.

The lines are evenly spaced, ``2 pi / N`` apart, index 0 at the robot's front, counter-clockwise
(:func:`line_angles`): every producer here makes them so, and the planners rely on it (the
IDWA's windows count lines to measure angles). A scan with other angles is refused.

Unusable lines. A camera whose own body or mirror mount hides the floor along some lines (the
self-mask, :mod:`omnilab.vision.stage`) marks them in ``usable`` (default: every line usable). Such a
line reports ``inf`` (nothing known), never an obstacle at the body's edge. Planners do not read
``usable`` themselves: they plan on :meth:`Scan.for_planning`, where each unusable line takes
the nearer of the ranges of the nearest usable line on either side (and the same for the
boundary; or its own range, if something, e.g. :class:`BlindMemory`, gave it a nearer one): an
unknown direction is assumed no freer than its neighbours. This is conservative
for the narrow gaps a mount leaves (one or two 3-degree lines: an obstacle near enough to matter
is wider than the gap and shows on the neighbours); wide gaps are refused by the vision stage
(``max_blind_gap_deg``: the frame is flagged and the robot stops). A scan whose lines are all
usable is returned unchanged, so every planner behaves exactly as before on such scans.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from omnilab.geometry import polar_to_cartesian, twist_motion

DEFAULT_LINES = 120  # the team's 120 lines, 3 degrees apart
ANGLE_TOLERANCE = 1e-9  # rad, how far a scan's line angle may lie from line_angles(n)


def line_angles(n: int = DEFAULT_LINES) -> NDArray[np.float64]:
    """Angles (rad) of ``n`` evenly spaced scan lines, index 0 at the front, CCW, in [-pi, pi)."""
    return _line_angles(int(n)).copy()


def shared_line_angles(n: int = DEFAULT_LINES) -> NDArray[np.float64]:
    """:func:`line_angles` as one read-only array per ``n``, shared: a :class:`Scan` given it
    neither copies nor re-checks it (a producer that makes a scan every frame passes this)."""
    return _line_angles(int(n))


def line_directions(angles: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(cos, sin) (N,) of the line ``angles`` (rad), the same floats as ``np.cos(angles)`` and
    ``np.sin(angles)``: for :func:`shared_line_angles` worked out once (read-only), for any other
    angles at each call."""
    angles = np.asarray(angles)
    if angles.ndim == 1 and angles.shape[0] >= 4 and angles is _line_angles(angles.shape[0]):
        return _line_directions(angles.shape[0])
    return np.cos(angles), np.sin(angles)


@functools.lru_cache(maxsize=64)
def _line_directions(n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    c, s = np.cos(_line_angles(n)), np.sin(_line_angles(n))
    c.setflags(write=False)
    s.setflags(write=False)
    return c, s


@functools.lru_cache(maxsize=64)
def _line_angles(n: int) -> NDArray[np.float64]:
    """:func:`line_angles` computed once per ``n`` (read-only)."""
    if n < 4:
        raise ValueError(f"a scan needs at least 4 lines, got {n}")
    a = np.arange(n) * (2.0 * np.pi / n)
    a = (a + np.pi) % (2.0 * np.pi) - np.pi
    a.setflags(write=False)
    return a


@functools.lru_cache(maxsize=64)
def _all_usable(n: int) -> NDArray[np.bool_]:
    """The ``usable`` mask of a scan of ``n`` lines that has no unusable line: one read-only
    array per ``n``, shared (most scans have no self-mask)."""
    u = np.ones(n, dtype=bool)
    u.setflags(write=False)
    return u


@dataclass(frozen=True, eq=False)
class Scan:
    """N scan lines. Arrays are read-only copies; build one with :meth:`from_ranges`."""

    angles: NDArray[np.float64]  # (N,) rad, robot frame, CCW from the front
    ranges: NDArray[np.float64]  # (N,) m to the first obstacle; inf = nothing seen
    boundary: NDArray[np.float64]  # (N,) m to the first boundary line; inf = none seen
    max_range: float = 4.0  # m, farthest distance this source can report
    time: float = 0.0  # s, when the frame behind this scan was captured
    hit_px: NDArray[np.float64] | None = field(default=None)  # (N, 2) (u, v) px of obstacle hits, NaN = none
    boundary_px: NDArray[np.float64] | None = field(default=None)  # (N, 2) px of boundary hits
    usable: NDArray[np.bool_] | None = field(default=None)  # (N,) line has usable floor; None = all

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_range) and self.max_range > 0):
            raise ValueError(f"Scan.max_range must be a positive number, got {self.max_range}")
        angles = self.angles
        shared = (isinstance(angles, np.ndarray) and angles.ndim == 1 and angles.shape[0] >= 4
                  and angles is _line_angles(angles.shape[0]))  # shared_line_angles(n): checked once
        if not shared:
            angles = np.array(angles, dtype=float)
            if angles.ndim != 1 or angles.shape[0] < 4:
                raise ValueError(f"Scan.angles must be a 1-D array of at least 4 angles, got shape {angles.shape}")
            if not np.isfinite(angles).all():
                raise ValueError("Scan.angles must be finite")
        n = angles.shape[0]
        if not shared:
            off = (angles - _line_angles(n) + np.pi) % (2.0 * np.pi) - np.pi
            if np.abs(off).max() > ANGLE_TOLERANCE:
                i = int(np.argmax(np.abs(off)))
                raise ValueError(f"Scan.angles must be {n} evenly spaced lines, 2 pi / {n} apart from index 0 at "
                                 f"the front, counter-clockwise (line_angles({n})); line {i} is off by {off[i]:.3g} rad")
            angles.setflags(write=False)
        object.__setattr__(self, "angles", angles)
        for name in ("ranges", "boundary"):
            a = np.array(getattr(self, name), dtype=float)  # a copy: the caller keeps its own
            if a.shape != (n,):
                raise ValueError(f"Scan.{name} must have shape ({n},), got {a.shape}")
            if not a.min() >= 0:  # NaN (the minimum of an array holding one) or negative: which one, then
                if np.isnan(a).any():
                    raise ValueError(f"Scan.{name} contains NaN; use inf for 'nothing seen'")
                raise ValueError(f"Scan.{name} contains negative distances")
            np.copyto(a, np.inf, where=a > self.max_range)  # beyond the source's range is "nothing seen"
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if self.usable is None:
            object.__setattr__(self, "usable", _all_usable(n))
        else:
            u = np.array(self.usable)
            if u.shape != (n,) or u.dtype != bool:
                raise ValueError(f"Scan.usable must be a ({n},) bool array, got {u.dtype} {u.shape}")
            u.setflags(write=False)
            object.__setattr__(self, "usable", u)
        for name in ("hit_px", "boundary_px"):
            a = getattr(self, name)
            if a is not None:
                a = np.array(a, dtype=float)
                if a.shape != (n, 2):
                    raise ValueError(f"Scan.{name} must have shape ({n}, 2), got {a.shape}")
                a.setflags(write=False)
                object.__setattr__(self, name, a)

    @classmethod
    def cast(cls, ranges: NDArray[np.float64], boundary: NDArray[np.float64], max_range: float,
             time: float) -> Scan:
        """The scan of an exact ray cast along :func:`shared_line_angles` whose ``ranges`` and
        ``boundary`` (fresh (N,) float64 arrays the caller gives away) already are what the checks
        of the constructor make of them: no NaN, nothing negative, inf beyond ``max_range``
        (:func:`omnilab.sim.raycast.cast_rays` makes them so), every line usable. They are made
        read-only and taken as they are, not copied and checked again (the simulator's scan of
        every frame; tests/test_scan.py holds it equal to the checked scan)."""
        if not (math.isfinite(max_range) and max_range > 0):
            raise ValueError(f"Scan.max_range must be a positive number, got {max_range}")
        n = ranges.shape[0]
        ranges.setflags(write=False)
        boundary.setflags(write=False)
        scan = object.__new__(cls)
        scan.__dict__.update(angles=_line_angles(n), ranges=ranges, boundary=boundary, max_range=max_range,
                             time=time, hit_px=None, boundary_px=None, usable=_all_usable(n))
        return scan

    @classmethod
    def from_ranges(
        cls,
        ranges: NDArray[np.float64],
        boundary: NDArray[np.float64] | None = None,
        *,
        angles: NDArray[np.float64] | None = None,
        max_range: float = 4.0,
        time: float = 0.0,
    ) -> Scan:
        """A scan from any source of distances; angles default to :func:`line_angles`."""
        ranges = np.asarray(ranges, dtype=float)
        if angles is None:
            angles = line_angles(ranges.shape[0])
        if boundary is None:
            boundary = np.full(ranges.shape, np.inf)
        return cls(angles=angles, ranges=ranges, boundary=boundary, max_range=max_range, time=time)

    @property
    def all_usable(self) -> bool:
        return self.usable is _all_usable(self.n) or bool(self.usable.all())

    def for_planning(self) -> Scan:
        """The scan a planner plans on: itself when every line is usable, else a copy whose
        unusable lines take the nearer range of the nearest usable line on each side, or their own if nearer (module
        docstring); with no usable line at all, every line is inf (the vision stage flags
        such a frame, and the pipeline stops)."""
        if self.all_usable:
            return self
        n, ok = self.n, self.usable
        idx = np.arange(n)
        if not ok.any():
            return Scan(self.angles, np.full(n, np.inf), np.full(n, np.inf), self.max_range, self.time)
        good = idx[ok]
        # nearest usable line counter-clockwise (higher index) and clockwise, on the circle
        pos = np.searchsorted(good, idx)
        up = good[pos % good.size]
        down = good[(pos - 1) % good.size]
        up = np.where(ok, idx, up)
        down = np.where(ok, idx, down)

        def fill(a: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.where(ok, a, np.minimum(a, np.minimum(a[up], a[down])))

        return Scan(self.angles, fill(self.ranges), fill(self.boundary), self.max_range, self.time,
                    self.hit_px, self.boundary_px)

    @property
    def n(self) -> int:
        return int(self.angles.shape[0])

    @property
    def valid(self) -> NDArray[np.bool_]:
        """(N,) True where the line saw an obstacle within ``max_range``."""
        return np.isfinite(self.ranges)

    @property
    def boundary_valid(self) -> NDArray[np.bool_]:
        return np.isfinite(self.boundary)

    @property
    def resolution(self) -> float:
        """Angle (rad) between neighbouring lines."""
        return 2.0 * np.pi / self.n

    def points(self) -> NDArray[np.float64]:
        """(K, 2) obstacle hit points in the robot frame (m), valid lines only."""
        v = self.valid
        return polar_to_cartesian(self.ranges[v], self.angles[v])

    def boundary_points(self) -> NDArray[np.float64]:
        """(K, 2) boundary-line hit points in the robot frame (m)."""
        v = self.boundary_valid
        return polar_to_cartesian(self.boundary[v], self.angles[v])

    def nearest(self) -> tuple[float, float]:
        """(distance m, angle rad) of the closest obstacle; (inf, 0) when nothing is seen."""
        if not self.valid.any():
            return float("inf"), 0.0
        i = int(np.argmin(self.ranges))
        return float(self.ranges[i]), float(self.angles[i])


def move_points(points: NDArray[np.float64], velocity: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """Robot-frame points (K, 2) m seen ``dt`` s ago, in the robot frame now, the robot having
    moved at the constant robot-frame velocity ``velocity`` = (vx m/s, vy m/s, omega rad/s).

    Exact for a constant twist: over ``dt`` the robot turns by ``a = omega dt`` and moves by the
    arc's chord, ``(vx, vy) dt`` turned by ``a / 2`` and scaled by ``sinc(a / 2)``; a fixed point
    ``p`` is then at ``R(-a) (p - chord)`` (:func:`omnilab.geometry.twist_motion`)."""
    vx, vy, om = (float(x) for x in velocity)
    dx, dy, a = twist_motion(vx, vy, om, dt)
    c, s = np.cos(a), np.sin(a)
    q = np.asarray(points, dtype=float) - np.array([dx, dy])
    return np.column_stack([c * q[:, 0] + s * q[:, 1], -s * q[:, 0] + c * q[:, 1]])


class BlindMemory:
    """A short memory for the stretch of floor the robot's own body hides (the blind zone).

    A camera whose body image reaches out to ``blind[i]`` m along line ``i`` sees nothing
    nearer: a box beside the robot is seen where the body's image ends, or not at all. Real
    teams keep what they saw a moment ago. Each frame, the obstacle hits within
    ``reach`` m (the lines' seen edges, not the guesses at the body's edge or past the mount) are kept as points in
    the robot frame; every later frame moves them by the robot's own motion (odometry, the
    velocity given, over the time between the frames' capture times, :func:`move_points`) and
    forgets them after ``hold`` s. A remembered point is used only where the frame cannot see:
    inside the blind zone of the line it now lies on (nearer than ``blind[i]``). There it
    shortens the line's range to the point's distance; a line whose hit lies at the body's
    edge (``at_edge[i]``: the obstacle reaches in under the body's image, reported at the
    nearest the robot could be) takes the remembered distance instead of that guess. A line the
    mask leaves unusable (along the rod) sees nothing at all, so any remembered point on it is
    used (:meth:`Scan.for_planning` then takes the nearer of it and the neighbours). Floor the
    frame sees is always the frame's. The memory starts empty, and a time going backwards or a
    gap longer than ``hold`` clears it.
    """

    def __init__(self, hold: float, reach: float = 1.0) -> None:
        if not (np.isfinite(hold) and hold > 0):
            raise ValueError(f"BlindMemory.hold must be a positive number of seconds, got {hold}")
        if not (np.isfinite(reach) and reach > 0):
            raise ValueError(f"BlindMemory.reach must be a positive distance in m, got {reach}")
        self.hold = float(hold)
        self.reach = float(reach)
        self.reset()

    def reset(self) -> None:
        self.points = np.zeros((0, 2))  # (K, 2) m, robot frame at self.time
        self.stamps = np.zeros(0)  # (K,) s, capture time each point was seen
        self.time: float | None = None

    def update(self, scan: Scan, blind: NDArray[np.float64], at_edge: NDArray[np.bool_],
               velocity: NDArray[np.float64], guessed: NDArray[np.bool_] | None = None) -> Scan:
        """The scan with its blind zones filled from memory; then remember this frame's hits.

        ``blind`` (N,) m: where each line's view of the floor begins; ``at_edge`` (N,) bool: the
        line's hit is the estimate at the body's edge; ``velocity`` (3,) robot frame (vx, vy, omega)
        over the time since the last frame; ``guessed`` (N,) bool: lines whose range is a guess,
        not a seen edge (default ``at_edge``; e.g. also a hit past the mount reported at the
        nearest it could be), which are not remembered."""
        n, t = scan.n, float(scan.time)
        if self.time is None or t < self.time or t - self.time > self.hold:
            self.points, self.stamps = np.zeros((0, 2)), np.zeros(0)
        elif t > self.time and self.points.size:
            self.points = move_points(self.points, velocity, t - self.time)
        self.time = t
        fresh = t - self.stamps <= self.hold
        self.points, self.stamps = self.points[fresh], self.stamps[fresh]
        ranges = scan.ranges
        if self.points.size:
            d = np.hypot(self.points[:, 0], self.points[:, 1])
            line = np.rint(np.arctan2(self.points[:, 1], self.points[:, 0]) / scan.resolution).astype(np.int64) % n
            use = np.where(scan.usable[line], d < blind[line], True)  # an unusable line sees nothing at all
            mem = np.full(n, np.inf)
            np.minimum.at(mem, line[use], d[use])
            known = np.isfinite(mem)
            if known.any():
                ranges = np.where(known & at_edge, mem, np.where(known, np.minimum(ranges, mem), ranges))
        guess = at_edge if guessed is None else (guessed | at_edge)
        keep = np.isfinite(scan.ranges) & scan.usable & ~guess & (scan.ranges <= self.reach)
        if keep.any():
            pts = polar_to_cartesian(scan.ranges[keep], scan.angles[keep])
            self.points = np.concatenate([self.points, pts])
            self.stamps = np.concatenate([self.stamps, np.full(pts.shape[0], t)])
        if ranges is scan.ranges:
            return scan
        return Scan(scan.angles, ranges, scan.boundary, scan.max_range, scan.time, scan.hit_px, scan.boundary_px,
                    scan.usable)
