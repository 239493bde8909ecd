"""What one IDWA step decided, as debug records (angles rad in the robot frame, distances m).

:class:`FreeArea` is one free area of one window (Fig. 17) with its width (Eq. 11) and heading
(Eq. 14); :class:`WindowResult` one dynamic window's look; :class:`IDWADebug` the whole step:
both windows, Eq. 14's values, the speed and the decided velocity. A record holds what the
planner decided, never a command it did not send: the command (after the velocity window and
the limits) is the planner's :class:`~omnilab.planning.base.PlanResult` ``command``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class FreeArea:
    """One free area (Fig. 17) in one window; angles in the robot frame (rad)."""

    start: int  # index of its first (most clockwise) free line
    n_lines: int  # number of free lines
    first_angle: float  # rad, angle of the first free line
    last_angle: float  # rad, angle of the last (most counter-clockwise) free line
    width: float  # m, Eq. 11's shortest chord between the bounding obstacles (inf: unbounded)
    chord: Array  # (2, 2) m, the two scan-line points that give the width (NaN when unbounded)
    lo: float  # rad, most clockwise admissible heading (right obstacle cleared), in the window
    hi: float  # rad, most counter-clockwise admissible heading (left obstacle cleared)
    heading: float  # rad, theta_Vnew in this area (Eq. 14)
    cost: float  # rad, |heading - window target|: Fig. 17's priority (smaller is better)
    wide_enough: bool  # width >= 2 r + margin and lo <= hi
    bind_angle: float  # rad, X: the obstacle line that binds the heading (Eq. 12's theta_min)
    bind_distance: float  # m, D_R of that line (inf when none)
    deflected: bool  # Eq. 14 first case: theta_V did not clear and was deflected


@dataclass(frozen=True, eq=False)
class WindowResult:
    """Debug record of one dynamic window."""

    name: str  # "I" or "II"
    center: float  # rad, robot frame: the sector's centre (target direction / window I heading)
    half_sector: float  # rad
    distance: float  # m, lines blocked nearer than this
    target: float  # rad, the direction this window aims for
    blocked: NDArray[np.bool_]  # (N,) after merging short runs
    areas: tuple[FreeArea, ...]  # every free area seen in the sector
    chosen: int  # index into areas, -1 when none is wide enough
    heading: float  # rad, this window's heading (the target when nothing was chosen)
    widened: bool = False  # window I had to widen its sector


@dataclass(frozen=True, eq=False)
class IDWADebug:
    """Everything one IDWA step decided (angles rad in the robot frame, distances m)."""

    goal_robot: Array  # (2,) m
    goal_distance: float  # m
    window1: WindowResult  # dynamic window I (far)
    window2: WindowResult  # dynamic window II (near)
    effective_ranges: Array  # (N,) m, obstacles and (optionally) boundary lines
    theta_V: float  # rad, Eq. 13: direction of the target (signed)
    theta_Vnew: float  # rad, Eq. 14: the final heading
    theta_min: float  # rad, Eq. 12: direction X of the obstacle line closest to the target path
    theta_R: float  # rad, angle between that window's target direction and that line
    D_R: float  # m, distance of that line
    deflected: bool  # Eq. 14's first case applied in window II's (or else window I's) area
    fallback: str  # "" | "no area in window II" | "blocked ahead" | "at goal"
    ahead_distance: float  # m, nearest thing within the ahead cone of the heading
    free_run: float  # m, the body's free run along the heading (path_speed "free_run"; NaN: not computed)
    speed: float  # m/s, |v| decided
    v_desired: Array  # (2,) m/s, Eq. 9 of (theta_Vnew, speed): the decided velocity (then the face guard's)
    omega: float = 0.0  # rad/s, the rotation decided (omega + the alignment, within the angular window)

    @property
    def areas_scored(self) -> tuple[tuple[str, int, float, float, bool], ...]:
        """Every area of both windows as (window, area, width m, cost rad, chosen)."""
        return tuple((w.name, i, a.width, a.cost, i == w.chosen) for w in (self.window1, self.window2)
                     for i, a in enumerate(w.areas))
