"""SPA, the space-perception approach (the paper's section 3, Fig. 14): IDWA, then APF protection.

The flow of Fig. 14: the improved DWA (:mod:`omnilab.planning.idwa`) chooses the most suitable
motion ``v_new`` (a direction and the configured speed, Eq. 9); "subsequently, the path is
recorrected by the artificial potential field algorithm to avoid nearby obstacles" (Eqs. 6-8,
:func:`omnilab.planning.apf.apf_protect`: attraction ``alpha v_new`` along IDWA's velocity,
repulsion from obstacles and boundary lines within ``d_s``); "finally, a motion vector is
produced to make the robot move". The motion vector then passes the velocity-space dynamic window
(only what the accelerations reach within one control period) and the velocity limits, once
(:func:`omnilab.planning.idwa.command_of`): the IDWA only decides, it sends nothing itself. The
window starts from the measured velocity (the paper's V_d), or with ``window_origin: commanded``
(ours) from the last command (:func:`window_origin`).

The same protection applied to another planner's proposal gives the "original DWA + APF" of
Table 2 (:class:`Protected`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from omnilab.params import Params, ParamsError
from omnilab.planning.apf import ApfDebug, APFParams, apf_protect
from omnilab.planning.base import Command, Planner, PlanResult, VelocityLimits, make_record
from omnilab.planning.idwa import IDWA, IDWADebug, IDWAParams, command_of
from omnilab.scan import Scan

Array = NDArray[np.float64]
WINDOW_ORIGINS = ("measured", "commanded")


@dataclass(frozen=True)
class SPAParams(Params):
    """SPA = the IDWA's parameters and the APF protection's (data/methods/spa.yaml)."""

    idwa: IDWAParams = field(default_factory=IDWAParams)  # the improved DWA (section 3)
    apf: APFParams = field(default_factory=APFParams)  # the protection (Eqs. 6-8)
    accel_window: bool = True  # keep the protected command within max_accel * dt of the velocity
    repulsion_speed: Literal["configured", "decided"] = "configured"  # Eq. 7's |v|: the user speed |
    #   the IDWA's decided speed, at least min_speed (ours: at 1 m/s the configured |v| makes the
    #   repulsion four times the paper's while the robot creeps past an obstacle)
    window_origin: Literal["measured", "commanded"] = "measured"  # the velocity window around the
    #   measured velocity (the paper's V_d) | around the last command (ours: the base's own set point)

    def __post_init__(self) -> None:
        if self.window_origin not in WINDOW_ORIGINS:
            raise ParamsError(f"window_origin must be one of {WINDOW_ORIGINS}, got {self.window_origin!r}")


@dataclass(frozen=True, eq=False)
class ProtectedDebug:
    """One protected step: the proposal, the APF's forces and the command."""

    inner: object  # the proposing planner's debug record (IDWADebug for SPA, DWADebug, ...)
    apf: ApfDebug  # attraction, repulsion, forces, local-minimum flag
    v_new: Array  # (2,) m/s, the proposed translational velocity (robot frame)
    v_protected: Array  # (2,) m/s, apf_protect's velocity, before window and limits
    command: Array  # (3,) m/s, m/s, rad/s, what is sent
    window_from: Array  # (3,) m/s, m/s, rad/s, the velocity the window started from


def protect(v_new: Array, omega: float, scan: Scan, velocity_robot: Array, dt: float, apf: APFParams,
            limits: VelocityLimits, accel_window: bool = True, speed: float | None = None
            ) -> tuple[Command, ApfDebug, Array]:
    """APF protection of a proposed velocity ``v_new`` (2,) m/s (Eq. 7's |v| ``speed`` m/s; None:
    ``apf.speed``), then the velocity window and the limits. Returns (command, APF debug,
    protected velocity (2,))."""
    v_prot, dbg = apf_protect(v_new, scan, apf, speed)
    vx, vy = v_prot.tolist()
    vel = np.asarray(velocity_robot, dtype=float).reshape(3)
    return command_of(vx, vy, float(omega), vel, dt, limits, accel_window), dbg, v_prot


def window_origin(velocity_robot: Array, sent: Command | None, origin: str) -> Array:
    """(3,) the velocity the window of the next command starts from: the measured ``velocity_robot``
    (``origin`` "measured", the paper's V_d; also before the first command), or the last command's
    (vx, vy) with the measured omega ("commanded").

    The base ramps its set point towards each command at ``max_accel`` and its motors trail the set
    point (a first-order lag, time constant tau), so while the speed changes at a rate a the
    measured speed trails the last command by about ``a tau``. A window around the measured
    velocity asks for ``max_accel * dt`` from a point already about ``a tau`` behind, so each
    command moves only about ``max_accel dt - a tau`` from the last: the base changes its speed at
    about ``a = max_accel dt / (dt + tau)``, half of ``max_accel`` with tau 0.05 s at 20 Hz (the
    simulated base brakes from 1 m/s at 1.4-1.6 of its 2.5 m/s^2: the set point reaches each
    command early in the period, so the lag is a little shorter). Around the last command each
    command moves the whole ``max_accel dt``: the base brakes and accelerates at ``max_accel``
    (from 1 m/s it stops within ``v^2 / (2 max_accel) + v tau``)."""
    vel = np.asarray(velocity_robot, dtype=float).reshape(3)
    if origin == "measured" or sent is None:
        return vel
    return np.array([sent.vx, sent.vy, vel[2]])


class SPA:
    """The paper's method as a :class:`~omnilab.planning.base.Planner`: IDWA's decision
    protected by the APF of Eqs. 6-8, then sent (velocity window and limits, once)."""

    name = "spa"

    def __init__(self, params: SPAParams | None = None, limits: VelocityLimits | None = None) -> None:
        self.params = params or SPAParams()
        self.limits = limits or VelocityLimits()
        self.idwa = IDWA(self.params.idwa, self.limits)
        self._sent: Command | None = None  # the last command (the window's origin when "commanded")

    def reset(self) -> None:
        self.idwa.reset()
        self._sent = None

    def step(self, scan: Scan, goal_robot: Array, velocity_robot: Array, dt: float) -> PlanResult:
        scan = scan.for_planning()  # unusable lines: no freer than their neighbours (omnilab.scan)
        d: IDWADebug = self.idwa.plan(scan, goal_robot, velocity_robot, dt)
        speed = max(d.speed, self.params.idwa.min_speed) if self.params.repulsion_speed == "decided" else None
        origin = window_origin(velocity_robot, self._sent, self.params.window_origin)
        cmd, apf_dbg, v_prot = protect(d.v_desired, d.omega, scan, origin, dt, self.params.apf, self.limits,
                                       self.params.accel_window, speed)
        self._sent = cmd
        return PlanResult(cmd, make_record(ProtectedDebug, inner=d, apf=apf_dbg, v_new=d.v_desired,
                                           v_protected=v_prot, command=cmd.as_array(), window_from=origin))


class Protected:
    """Any planner's command protected by the same APF (the "original DWA + APF" of Table 2).

    The inner planner's (vx, vy) is the proposal ``v_new``; its omega is kept.
    """

    def __init__(self, inner: Planner, apf: APFParams, limits: VelocityLimits | None = None,
                 name: str | None = None, accel_window: bool = True) -> None:
        self.inner = inner
        self.apf = apf
        self.limits = limits or inner.limits
        self.name = name or f"{inner.name}_apf"
        self.accel_window = accel_window

    def reset(self) -> None:
        self.inner.reset()

    def step(self, scan: Scan, goal_robot: Array, velocity_robot: Array, dt: float) -> PlanResult:
        scan = scan.for_planning()  # unusable lines: no freer than their neighbours (omnilab.scan)
        res = self.inner.step(scan, goal_robot, velocity_robot, dt)
        v_new = np.array([res.command.vx, res.command.vy])
        cmd, apf_dbg, v_prot = protect(v_new, res.command.omega, scan, velocity_robot, dt, self.apf,
                                       self.limits, self.accel_window)
        return PlanResult(cmd, ProtectedDebug(res.debug, apf_dbg, v_new, v_prot, cmd.as_array(),
                                                np.asarray(velocity_robot, dtype=float).reshape(3)))
