"""Baselines that are not methods of the paper: lower bounds for the tests and the tables."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from omnilab.params import Params
from omnilab.planning.base import PlanResult, VelocityLimits, limit_command
from omnilab.scan import Scan


@dataclass(frozen=True)
class StraightParams(Params):
    """The straight-line baseline has no parameters of its own (its speed is the run's speed)."""


class GoStraight:
    """Translate straight at the goal at full speed, seeing nothing.

    Not one of the paper's methods: a lower bound, and the robot the tests drive into a box.
    """

    name = "straight"

    def __init__(self, params: StraightParams | None = None, limits: VelocityLimits | None = None) -> None:
        self.params = params or StraightParams()
        self.limits = limits or VelocityLimits()

    def reset(self) -> None:
        """Nothing to forget."""

    def step(self, scan: Scan, goal_robot: NDArray[np.float64], velocity_robot: NDArray[np.float64],
             dt: float) -> PlanResult:
        g = np.asarray(goal_robot, dtype=float)
        d = float(np.hypot(g[0], g[1]))
        v = g / d * self.limits.max_speed if d > 0 else np.zeros(2)
        return PlanResult(limit_command(np.array([v[0], v[1], 0.0]), self.limits))
