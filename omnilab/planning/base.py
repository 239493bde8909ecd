"""The common planner interface: a scan, a goal and the current velocity in; a command out.

Every method of the paper's Table 2 (``dwa``, ``apf``, ``dwa_apf``, ``spa``) is a
:class:`Planner`. A planner may keep state between frames (the gap it chose last), so it is a
small class around pure functions; ``step`` returns the command and a debug record that viz
logs and tests assert on. Commands leave a planner only through :func:`limit_command`, so they
are always finite and within the configured :class:`VelocityLimits`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from omnilab.params import Params, check_positive
from omnilab.scan import Scan

T = TypeVar("T")


@dataclass(frozen=True)
class VelocityLimits(Params):
    """What the base may be asked to do (robot frame)."""

    max_speed: float = 0.25  # m/s, translational speed |(vx, vy)| (the paper's trials)
    max_omega: float = 2.0  # rad/s
    max_accel: float = 1.0  # m/s^2, translational
    max_alpha: float = 4.0  # rad/s^2

    def __post_init__(self) -> None:
        for name in ("max_speed", "max_omega", "max_accel", "max_alpha"):
            check_positive(name, getattr(self, name))


@dataclass(frozen=True, slots=True)
class Command:
    """A body-velocity command in the robot frame."""

    vx: float = 0.0  # m/s, forward
    vy: float = 0.0  # m/s, left
    omega: float = 0.0  # rad/s, CCW

    def __post_init__(self) -> None:
        if not (math.isfinite(self.vx) and math.isfinite(self.vy) and math.isfinite(self.omega)):
            raise ValueError(f"Command must be finite, got {self.vx}, {self.vy}, {self.omega}")

    def as_array(self) -> NDArray[np.float64]:
        return np.array([self.vx, self.vy, self.omega])

    @property
    def speed(self) -> float:
        return float(np.hypot(self.vx, self.vy))


STOP = Command()


def limit_command(v: NDArray[np.float64] | Command, limits: VelocityLimits) -> Command:
    """Clamp (vx, vy, omega) into ``limits``; anything non-finite becomes a stop.

    The one limiter: every command a planner gives out passes here. It is exact at the limit:
    ``hypot(vx, vy) <= max_speed`` holds in floating point (scaling by ``max_speed / speed`` can
    leave the norm one ulp above; then both components step one ulp towards zero until it does
    not). Three numbers: plain floats and :mod:`math` (numpy only to accept any 3-element input);
    the speed norm is ``np.hypot``'s, as in the planners' array forms."""
    if isinstance(v, Command):
        vx, vy, omega = v.vx, v.vy, v.omega
    elif type(v) is tuple and len(v) == 3:  # (the planners' own (vx, vy, omega)) as floats, without numpy
        vx, vy, omega = float(v[0]), float(v[1]), float(v[2])
    else:
        vx, vy, omega = np.asarray(v, dtype=float).reshape(3).tolist()
    if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(omega)):
        return STOP
    speed = float(np.hypot(vx, vy))
    if speed > limits.max_speed:
        scale = limits.max_speed / speed
        vx, vy = vx * scale, vy * scale
        while float(np.hypot(vx, vy)) > limits.max_speed:  # at most a step or two
            vx = math.copysign(math.nextafter(abs(vx), 0.0), vx)  # towards zero, keeping the sign of a zero
            vy = math.copysign(math.nextafter(abs(vy), 0.0), vy)
    return Command(vx, vy, min(max(omega, -limits.max_omega), limits.max_omega))


def make_record(cls: type[T], **fields: Any) -> T:
    """An instance of the frozen dataclass ``cls`` holding ``fields`` (every field, by name).

    The same object ``cls(**fields)`` builds, without the generated ``__init__``'s one
    ``object.__setattr__`` per field (a 15-field debug record costs a few microseconds that
    way, several of them every control period): one update of the instance dict. Only for
    records without ``__post_init__`` (no validation is skipped); tests/test_kernels.py checks
    each record type the planners and the pipeline build this way."""
    obj = object.__new__(cls)
    obj.__dict__.update(fields)
    return obj


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A planner's output for one frame: the command and the method's debug record."""

    command: Command
    debug: Any = None


@runtime_checkable
class Planner(Protocol):
    """What the pipeline needs of a planner."""

    name: str
    limits: VelocityLimits

    def reset(self) -> None:
        """Forget state carried between frames (before a new trial)."""

    def step(self, scan: Scan, goal_robot: NDArray[np.float64], velocity_robot: NDArray[np.float64],
             dt: float) -> PlanResult:
        """One control period: ``goal_robot`` (2,) m in the robot frame, ``velocity_robot`` (3,)
        the current (vx m/s, vy m/s, omega rad/s), ``dt`` s the control period."""
