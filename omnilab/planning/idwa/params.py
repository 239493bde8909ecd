"""The IDWA's parameters: the paper's form (:class:`IDWAParams`' own fields) and our stages
after it, each its own parameter set, off by default (:mod:`omnilab.planning.idwa.stages`).

With every stage off (the defaults, ``omnilab/data/methods/spa_paper.yaml``) the IDWA is the
paper's: Eqs. 9-14, windows I and II, Eq. 14's cases, at a fixed speed slowed near obstacles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from omnilab.params import (
    Params,
    ParamsError,
    check_count,
    check_nonnegative,
    check_positive,
    check_range,
)
from omnilab.planning.idwa.areas import CROSSED_RULES, DEFLECTIONS


@dataclass(frozen=True)
class Braking(Params):
    """Ours, for speed: the distances that matter follow the braking distance (stages.braking)."""

    rule: Literal["paper", "braking"] = "paper"  # fixed distances (off) | distances follow the braking distance
    latency: float = 0.0  # s, sensing-to-motor delay beyond one control period (the reaction time)
    brake_fraction: float = 1.0  # 1, share of max_accel the braking rules count on (also speed_drops')

    def __post_init__(self) -> None:
        if self.rule not in ("paper", "braking"):
            raise ParamsError(f"rule must be 'paper' or 'braking', got {self.rule!r}")
        check_nonnegative("latency", self.latency)
        check_range("brake_fraction", self.brake_fraction, 0.05, 1.0)


PATH_SPEED_RULES = ("zones", "free_run")


@dataclass(frozen=True)
class PathSpeed(Params):
    """Ours, for speed: the speed from the body's free run along the heading (stages.free_run)."""

    rule: Literal["zones", "free_run"] = "zones"  # the ahead cone's slow zone (off) | the free run's braking speed
    margin: float = 0.05  # m, the swept band's half-width beyond the body's (< 0: narrower, grazes do not count)
    stop_gap: float = 0.10  # m, the gap to what lies on the path at which the speed is down to min_speed
    along: Literal["heading", "both"] = "heading"  # the run along the heading | the shorter of it and the velocity's

    def __post_init__(self) -> None:
        if self.rule not in PATH_SPEED_RULES:
            raise ParamsError(f"rule must be one of {PATH_SPEED_RULES}, got {self.rule!r}")
        check_range("margin", self.margin, -0.2, 0.5)
        check_nonnegative("stop_gap", self.stop_gap)
        if self.along not in ("heading", "both"):
            raise ParamsError(f"along must be 'heading' or 'both', got {self.along!r}")


@dataclass(frozen=True)
class SpeedDrops(Params):
    """Ours, for speed: slow before a sharp turn and for the destination (stages.speed_drops)."""

    turn_time: float = 0.0  # s, slow down so the velocity can turn to the heading in this time (0: off)
    goal_slowdown: bool = False  # slow down to stop at the destination (braking distance to the goal)

    def __post_init__(self) -> None:
        check_nonnegative("turn_time", self.turn_time)


@dataclass(frozen=True)
class Widening(Params):
    """Ours: window I's widening with hysteresis (stages.widening; 1 and 1: the paper's, off)."""

    widen_after: int = 1  # frames, window I widens after this many frames without an area (1: at once)
    narrow_after: int = 1  # frames, window I turns back after this many frames with an area (1: at once)

    def __post_init__(self) -> None:
        check_count("widen_after", self.widen_after)
        check_count("narrow_after", self.narrow_after)


@dataclass(frozen=True)
class FaceGuard(Params):
    """Ours, for safety: never push a face into a box (stages.face_guard)."""

    time: float = 0.0  # s, close on a scan point at most at its gap to the body / this (0: off)

    def __post_init__(self) -> None:
        check_nonnegative("time", self.time)


@dataclass(frozen=True)
class Crossed(Params):
    """Ours: where the heading goes when both edges of an area bind (areas.crossed_heading)."""

    rule: Literal["middle", "nearer", "weighted"] = "middle"  # the bounds' middle | the nearer's | weighted

    def __post_init__(self) -> None:
        if self.rule not in CROSSED_RULES:
            raise ParamsError(f"rule must be one of {CROSSED_RULES}, got {self.rule!r}")


@dataclass(frozen=True)
class Alignment(Params):
    """Ours: turn the body to put a face square to the heading (stages.alignment)."""

    gain: float = 0.0  # 1/s, omega = gain * (the heading's angle from the nearest face's axis) (0: off)

    def __post_init__(self) -> None:
        check_nonnegative("gain", self.gain)


@dataclass(frozen=True)
class IDWAParams(Params):
    """Parameters of the improved DWA: the paper's form and the team's distances (its own fields),
    then our stages (the nested sets, all off by default)."""

    speed: float = 0.25  # m/s, configured travel speed (the paper's trials)
    min_speed: float = 0.08  # m/s, creep speed when something is close ahead
    slow_distance: float = 0.6  # m, start slowing when the way ahead is nearer than this (d_s)
    stop_distance: float = 0.3  # m, creep speed at or below this distance ahead
    ahead_half_angle: float = 0.5236  # rad (30 deg), cone around the heading that counts as ahead
    robot_half_width: float = 0.225  # m, r of Eq. 14 (the 0.45 m robot; the team used 0.20)
    width_margin: float = 0.05  # m, a free area must be at least 2 r + margin wide
    clearance: float = 0.10  # m, added to r in Eq. 14 (a square robot's corners reach 0.32 m)
    far_distance: float = 2.5  # m, dynamic window I (the team's "far")
    far_half_sector: float = 1.0472  # rad (60 deg), window I around the target direction
    far_wide_half_sector: float = 2.0944  # rad (120 deg), window I widened when nothing fits
    near_distance: float = 0.85  # m, dynamic window II (the team's "half-close", 80-90 cm)
    near_half_sector: float = 1.309  # rad (75 deg), window II around window I's heading
    min_free_run: int = 4  # lines, free runs shorter than this are merged into blocked
    min_blocked_run: int = 2  # lines, blocked runs shorter than this are merged into free (struts)
    chord_lines: int = 15  # lines of each bounding obstacle (nearest the gap) used in Eq. 11
    hysteresis: float = 0.2094  # rad (4 lines), margin by which a new area must beat the last one
    heading_rule: Literal["paper", "team"] = "paper"  # Eq. 14: target clipped into the area | team: middle
    deflection: str = "atan"  # one of areas.DEFLECTIONS: Eq. 14 "atan" | team "asin" | "square" body
    choice_rule: Literal["paper", "team"] = "paper"  # closest to the target (Fig. 17) | widest (team)
    boundary_as_obstacle: bool = True  # red boundary lines block scan lines like obstacles
    goal_tolerance: float = 0.05  # m, stop when the goal is this close
    accel_window: bool = True  # keep the command within max_accel * dt of the current velocity
    omega: float = 0.0  # rad/s, rotation asked for (0: the paper's pure translation)
    # Ours, each its own stage (stages.py), off by default:
    crossed: Crossed = field(default_factory=Crossed)  # both edges of an area bind
    braking: Braking = field(default_factory=Braking)  # d_s and window II follow the braking distance
    path_speed: PathSpeed = field(default_factory=PathSpeed)  # the speed from the free run along the heading
    speed_drops: SpeedDrops = field(default_factory=SpeedDrops)  # slow before turns and for the goal
    widening: Widening = field(default_factory=Widening)  # window I's widening hysteresis
    face_guard: FaceGuard = field(default_factory=FaceGuard)  # slide along a box face
    alignment: Alignment = field(default_factory=Alignment)  # turn a face square to the heading

    def __post_init__(self) -> None:
        for name in ("speed", "slow_distance", "robot_half_width", "far_distance", "near_distance",
                     "ahead_half_angle"):
            check_positive(name, getattr(self, name))
        for name in ("min_speed", "stop_distance", "width_margin", "clearance", "hysteresis", "goal_tolerance"):
            check_nonnegative(name, getattr(self, name))
        for name in ("far_half_sector", "far_wide_half_sector", "near_half_sector"):
            check_range(name, getattr(self, name), 1e-3, math.pi)
        check_range("omega", self.omega, -10.0, 10.0)
        if self.min_speed > self.speed:
            raise ParamsError(f"min_speed must be <= speed, got {self.min_speed} > {self.speed}")
        if self.stop_distance >= self.slow_distance:
            raise ParamsError("stop_distance must be < slow_distance")
        if self.near_distance > self.far_distance:
            raise ParamsError("near_distance (window II) must be <= far_distance (window I)")
        if self.far_wide_half_sector < self.far_half_sector:
            raise ParamsError("far_wide_half_sector must be >= far_half_sector")
        for name in ("min_free_run", "min_blocked_run", "chord_lines"):
            check_count(name, getattr(self, name))
        if self.heading_rule not in ("paper", "team"):
            raise ParamsError(f"heading_rule must be 'paper' or 'team', got {self.heading_rule!r}")
        if self.deflection not in DEFLECTIONS:
            raise ParamsError(f"deflection must be one of {DEFLECTIONS}, got {self.deflection!r}")
        if self.choice_rule not in ("paper", "team"):
            raise ParamsError(f"choice_rule must be 'paper' or 'team', got {self.choice_rule!r}")

    @property
    def required_width(self) -> float:
        """m, the narrowest free area the robot is sent through: 2 r + margin."""
        return 2.0 * self.robot_half_width + self.width_margin

    @property
    def clearance_radius(self) -> float:
        """m, Eq. 14's r: the half-width plus the clearance."""
        return self.robot_half_width + self.clearance
