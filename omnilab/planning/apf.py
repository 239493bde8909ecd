"""The artificial potential field (Khatib 1986; the paper's section 2.2.2, Eqs. 5.1-5.3 and 6-8).

Two forms, both on the robot-frame :class:`~omnilab.scan.Scan` (obstacle lines and, as the paper's
robot must stay inside the field, the red boundary lines, which repel too):

- **Khatib's APF as the paper writes it** (Eqs. 5.1-5.3), used by :class:`APF` (the "APF only"
  method of Table 2): ``F_att = alpha v`` with ``v`` the robot's velocity vector towards the goal
  at the user speed; ``F_rep = beta (d_s - d_ob)^2 |v|`` away from the obstacle when
  ``d_ob <= d_s``, zero outside; ``F = F_att + F_rep``. The repulsion starts at the safe
  distance ``d_s`` (not at the robot's radius: a pitfall listed in docs/field-and-camera.md). The robot moves with
  velocity F (capped by the limits), so where F vanishes it stalls: the local minimum of Fig. 11(b).
- **The omnidirectional form** (Eqs. 6-8), :func:`apf_protect`, which SPA and DWA+APF call on the
  velocity ``v_new`` proposed by another planner: ``F_att = alpha v_new`` and
  ``F_rep = beta (d_ob - d_s) (cos theta_R, sin theta_R) |v|`` (Eq. 7, linear in the distance,
  pointing away from the obstacle at angle theta_R since ``d_ob - d_s < 0``), ``F = F_att + F_rep``
  (Eq. 8), and the protected velocity is F. This is the default (``form="paper"``).
  ``form="team"`` is the variant in the authors' competition code (docs/field-and-camera.md): an attraction
  of magnitude ``d_s`` along v_new, minus ``(d_s - d_ob)`` along the direction of *every* scan line
  within d_s (obstacles and boundary lines); the result's direction is kept, at the speed of v_new.

``d_ob`` is a scan range, i.e. measured from the robot's centre (the camera axis), as in the team's
code where d_s = 60 cm is compared with scan distances. The paper takes ``d_ob`` as the distance to
the *closest* obstacle (``repulsion="closest"``: the closest obstacle line and the closest boundary
line each repel); ``repulsion="all"`` sums over every line within d_s.

Failure modes are reported, not hidden: a **local minimum** when |F| is small compared with the
attraction while the goal is still far, and (by :class:`OscillationMonitor`, kept by the class)
**oscillation** when the side to which F turns away from the goal flips back and forth over the
last steps, as between two obstacles (Fig. 11(a)).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from omnilab.params import (
    Params,
    ParamsError,
    check_count,
    check_nonnegative,
    check_positive,
    check_range,
)
from omnilab.planning.base import Command, PlanResult, VelocityLimits, limit_command, make_record
from omnilab.scan import Scan, line_directions

Array = NDArray[np.float64]

OBSTACLE = 0
BOUNDARY = 1


@dataclass(frozen=True)
class APFParams(Params):
    """Parameters of both APF forms (defaults: the paper's speed and the team's safe distance)."""

    alpha: float = 1.0  # 1, attraction gain (Eqs. 5.1, 6)
    beta: float = 16.0  # 1/m^2, repulsion gain of Eq. 5.2 (equilibrium 0.25 m inside d_s for alpha 1)
    beta_omni: float = 4.0  # 1/m, repulsion gain of Eq. 7 (apf_protect, form "paper")
    safe_distance: float = 0.60  # m, d_s: repulsion starts here (team's "close" distance)
    speed: float = 0.25  # m/s, |v| set by the user interface (the paper's trials)
    form: Literal["paper", "team"] = "paper"  # apf_protect: Eqs. 6-8 or the team's variant
    repulsion: Literal["closest", "all"] = "closest"  # which lines repel (paper: the closest)
    boundary_gain: float = 1.0  # 1, factor on the repulsion of boundary lines (0 = ignore them)
    arrive_radius: float = 0.3  # m, the attraction (APF class) falls linearly to 0 inside this
    goal_tolerance: float = 0.05  # m, the APF class stops within this distance of the goal
    local_min_ratio: float = 0.1  # 1, |F| < ratio |F_att| (goal not reached) = local minimum
    history: int = 40  # steps, window of the oscillation monitor (2 s at 20 Hz)
    oscillation_flips: int = 3  # flips of the turning side within the window = oscillation
    stall_steps: int = 10  # consecutive local-minimum steps = stalled
    deadband: float = 0.0873  # rad, turning angles below this (5 deg) count as straight

    def __post_init__(self) -> None:
        for name in ("alpha", "beta", "beta_omni", "boundary_gain", "arrive_radius", "goal_tolerance",
                     "deadband"):
            check_nonnegative(name, getattr(self, name))
        for name in ("safe_distance", "speed"):
            check_positive(name, getattr(self, name))
        check_range("local_min_ratio", self.local_min_ratio, 0.0, 1.0)
        for name in ("history", "oscillation_flips", "stall_steps"):
            check_count(name, getattr(self, name))
        if self.form not in ("paper", "team"):
            raise ParamsError(f"form must be 'paper' or 'team', got {self.form!r}")
        if self.repulsion not in ("closest", "all"):
            raise ParamsError(f"repulsion must be 'closest' or 'all', got {self.repulsion!r}")


@dataclass(frozen=True, eq=False)
class Repulsors:
    """The scan lines that repel (K of them), robot frame."""

    angles: Array  # (K,) rad, direction of the obstacle (theta_R)
    distances: Array  # (K,) m, d_ob
    kind: NDArray[np.int8]  # (K,) OBSTACLE (0) or BOUNDARY (1)
    gain: Array  # (K,) 1, boundary_gain for boundary lines, 1 otherwise

    @property
    def directions(self) -> Array:
        """(K, 2) unit vectors from the robot towards each obstacle."""
        out = np.empty((self.angles.shape[0], 2))
        np.cos(self.angles, out=out[:, 0])
        np.sin(self.angles, out=out[:, 1])
        return out


def repulsors(scan: Scan, params: APFParams) -> Repulsors:
    """The lines within d_s that repel: the closest obstacle and the closest boundary line
    (``repulsion="closest"``) or all of them (``"all"``)."""
    if params.repulsion == "closest":
        return _closest_repulsors(scan, params)[0]
    kinds = (OBSTACLE, BOUNDARY) if params.boundary_gain != 0 else (OBSTACLE,)
    angles, dists, kind_list = [], [], []
    for kind in kinds:
        ranges = scan.boundary if kind == BOUNDARY else scan.ranges
        near = np.flatnonzero(ranges <= params.safe_distance)
        angles.append(scan.angles[near])
        dists.append(ranges[near])
        kind_list.append(np.full(near.size, kind, dtype=np.int8))
    kind_a = np.concatenate(kind_list)
    return Repulsors(angles=np.concatenate(angles), distances=np.concatenate(dists), kind=kind_a,
                     gain=np.where(kind_a == BOUNDARY, params.boundary_gain, 1.0))


def _closest_repulsors(scan: Scan, params: APFParams) -> tuple[Repulsors, list[float], list[float],
                                                                 list[tuple[float, float]]]:
    """:func:`repulsors` with ``repulsion="closest"`` (one argmin per kind: the first closest line,
    if within d_s), and the repulsors' distances (m), gains and directions (the floats of
    :attr:`Repulsors.directions`) as lists of floats."""
    angles, dists, kind_c, gains, directions = [], [], [], [], []
    cos, sin = line_directions(scan.angles)
    for kind in ((OBSTACLE, BOUNDARY) if params.boundary_gain != 0 else (OBSTACLE,)):
        ranges = scan.boundary if kind == BOUNDARY else scan.ranges
        k = int(ranges.argmin())
        dk = float(ranges[k])
        if dk <= params.safe_distance:
            angles.append(float(scan.angles[k]))
            dists.append(dk)
            kind_c.append(kind)
            gains.append(params.boundary_gain if kind == BOUNDARY else 1.0)
            directions.append((float(cos[k]), float(sin[k])))
    rep = make_record(Repulsors, angles=np.array(angles, dtype=float), distances=np.array(dists, dtype=float),
                      kind=np.array(kind_c, dtype=np.int8), gain=np.array(gains, dtype=float))
    return rep, dists, gains, directions


@dataclass(frozen=True, eq=False)
class ApfDebug:
    """Forces (robot frame, m/s) of one APF evaluation and what they mean."""

    attraction: Array  # (2,) F_att
    repulsion: Array  # (2,) F_rep, summed over the repulsors
    forces: Array  # (K, 2) repulsion of each repulsor
    repulsors: Repulsors
    force: Array  # (2,) F = F_att + F_rep
    velocity: Array  # (2,) the resulting (protected) velocity, before the limits
    form: str  # "khatib" (Eqs. 5.1-5.3), "paper" (Eqs. 6-8) or "team"
    local_minimum: bool  # |F| < local_min_ratio |F_att| while there is somewhere to go
    turn: float  # rad, angle from the attraction to F (positive = F turns left)
    oscillating: bool = False  # set by OscillationMonitor (classes only)
    stalled: bool = False  # local minimum for stall_steps consecutive steps (classes only)
    flips: int = 0  # flips of the turning side within the monitor's window

    @property
    def clearance(self) -> float:
        """m, the closest repelling distance (inf when nothing is within d_s)."""
        return float(self.repulsors.distances.min()) if self.repulsors.distances.size else float("inf")


def _turn(attraction: Array, force: Array) -> float:
    ax, ay, fx, fy = *attraction.tolist(), *force.tolist()
    if (ax == 0 and ay == 0) or (fx == 0 and fy == 0):  # a zero norm
        return 0.0
    return float(np.arctan2(ax * fy - ay * fx, attraction @ force))


def _local_minimum(attraction: Array, force: Array, ratio: float) -> bool:
    att, f = np.hypot([attraction[0], force[0]], [attraction[1], force[1]]).tolist()
    return att > 0 and f < ratio * att


def khatib_forces(goal_robot: Array, scan: Scan, params: APFParams) -> ApfDebug:
    """Eqs. 5.1-5.3: attraction ``alpha v`` towards the goal (v at the user speed, falling
    linearly inside ``arrive_radius``), repulsion ``beta (d_s - d_ob)^2 |v|`` away from each
    repulsor within d_s. ``goal_robot`` (2,) m; forces in m/s."""
    goal = np.asarray(goal_robot, dtype=float).reshape(2)
    if not np.isfinite(goal).all():
        raise ValueError(f"APF: goal_robot must be finite, got {goal}")
    dist = float(np.hypot(*goal))
    v = np.zeros(2)
    if dist > params.goal_tolerance:
        scale = 1.0 if params.arrive_radius == 0 else min(1.0, dist / params.arrive_radius)
        v = params.speed * scale * goal / dist
    attraction = params.alpha * v
    rep = repulsors(scan, params)
    magnitude = params.beta * (params.safe_distance - rep.distances) ** 2 * params.speed * rep.gain
    forces = -magnitude[:, None] * rep.directions
    repulsion = forces.sum(axis=0) if forces.size else np.zeros(2)
    force = attraction + repulsion
    return ApfDebug(attraction=attraction, repulsion=repulsion, forces=forces, repulsors=rep, force=force,
                    velocity=force.copy(), form="khatib",
                    local_minimum=dist > params.goal_tolerance and _local_minimum(attraction, force,
                                                                                  params.local_min_ratio),
                    turn=_turn(attraction, force))


def apf_protect(v_new_robot: Array, scan: Scan, params: APFParams, speed: float | None = None
                ) -> tuple[Array, ApfDebug]:
    """The omnidirectional APF (Eqs. 6-8) protecting a proposed velocity.

    ``v_new_robot`` (2,) m/s: the translational velocity another planner chose (DWA, IDWA);
    returns the protected velocity (2,) m/s (robot frame, before any limits) and the forces.

    - ``form="paper"`` (default): ``F = alpha v_new + sum beta_omni |v| (d_ob - d_s) (cos theta_R,
      sin theta_R)`` over the repulsors, ``|v| = speed`` (None: ``params.speed``); the protected
      velocity is F.
    - ``form="team"``: ``F = d_s v_new/|v_new| - sum (d_s - d_ob) (cos theta_R, sin theta_R)`` over
      every line within d_s (obstacles and, scaled by boundary_gain, boundary lines); the protected
      velocity is ``|v_new| F/|F|``. (``repulsion`` is ignored: the team used all lines.)
    """
    v_new = np.asarray(v_new_robot, dtype=float).reshape(-1)[:2]
    if v_new.shape != (2,) or not all(map(math.isfinite, v_new.tolist())):
        raise ValueError(f"apf_protect: v_new_robot must be 2 finite numbers (m/s), got {v_new_robot!r}")
    if params.form == "paper" and params.repulsion == "closest":
        return _protect_closest(v_new, scan, params, params.speed if speed is None else speed)
    if params.form == "paper":
        attraction = params.alpha * v_new
        rep = repulsors(scan, params)
        gain = params.beta_omni * (params.speed if speed is None else speed) * rep.gain * (rep.distances - params.safe_distance)
    else:
        rep = repulsors(scan, params.replace(repulsion="all"))
        speed_new = float(np.hypot(*v_new))
        attraction = (params.safe_distance * v_new / speed_new) if speed_new > 0 else np.zeros(2)
        gain = rep.gain * (rep.distances - params.safe_distance)
    forces = gain[:, None] * rep.directions
    repulsion = forces.sum(axis=0) if forces.size else np.zeros(2)
    force = attraction + repulsion
    if params.form == "paper":
        velocity = force.copy()
    else:
        norm = float(np.hypot(*force))
        velocity = force * (np.hypot(*v_new) / norm) if norm > 0 else np.zeros(2)
    debug = ApfDebug(attraction=attraction, repulsion=repulsion, forces=forces, repulsors=rep, force=force,
                     velocity=velocity, form=params.form,
                     local_minimum=_local_minimum(attraction, force, params.local_min_ratio),
                     turn=_turn(attraction, force))
    return velocity, debug


def _protect_closest(v_new: Array, scan: Scan, params: APFParams, speed: float) -> tuple[Array, ApfDebug]:
    """:func:`apf_protect`, ``form="paper"`` with ``repulsion="closest"`` (SPA's every control
    period) at Eq. 7's ``|v| = speed`` (m/s): the same operations in the same order on Python
    floats, as at most two lines repel (the closest obstacle line and the closest boundary line)."""
    vx, vy = v_new.tolist()
    ax, ay = params.alpha * vx, params.alpha * vy
    rep, dists, gains, directions = _closest_repulsors(scan, params)
    base = params.beta_omni * speed
    flat: list[float] = []
    rx = ry = 0.0
    for i, (g, dist, (cx, cy)) in enumerate(zip(gains, dists, directions)):
        gain = base * g * (dist - params.safe_distance)
        fx, fy = gain * cx, gain * cy
        flat += (fx, fy)
        rx, ry = (fx, fy) if i == 0 else (rx + fx, ry + fy)
    fx, fy = ax + rx, ay + ry
    # attraction, repulsion, force, velocity and the forces: views of one array
    vec = np.array([ax, ay, rx, ry, fx, fy, fx, fy, *flat])
    attraction, force = vec[0:2], vec[4:6]
    att, f = np.hypot(vec[0:5:4], vec[1:6:4]).tolist()  # _local_minimum's norms of (ax, ay), (fx, fy)
    if (ax == 0 and ay == 0) or (fx == 0 and fy == 0):  # _turn
        turn = 0.0
    else:
        turn = float(np.arctan2(ax * fy - ay * fx, attraction @ force))
    debug = make_record(ApfDebug, attraction=attraction, repulsion=vec[2:4], forces=vec[8:].reshape(-1, 2),
                        repulsors=rep, force=force, velocity=vec[6:8], form=params.form,
                        local_minimum=att > 0 and f < params.local_min_ratio * att, turn=turn, oscillating=False,
                        stalled=False, flips=0)
    return debug.velocity, debug


class OscillationMonitor:
    """Keeps the last ``params.history`` steps of an APF and flags oscillation and stalls.

    A *flip* is a change of the side (sign of :attr:`ApfDebug.turn`, ignoring turns below
    ``deadband``) to which the force turns away from the attraction, or a reversal of the force
    (more than 135 degrees between consecutive steps). Oscillating = at least
    ``oscillation_flips`` flips within the window; stalled = a local minimum for ``stall_steps``
    consecutive steps.
    """

    def __init__(self, params: APFParams) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        self._sides: deque[int] = deque(maxlen=self.params.history)
        self._reversals: deque[bool] = deque(maxlen=self.params.history)
        self._last_force: Array | None = None
        self._stall = 0

    def update(self, debug: ApfDebug) -> ApfDebug:
        """``debug`` with ``oscillating``, ``stalled`` and ``flips`` filled in from the history."""
        p = self.params
        side = 0 if abs(debug.turn) < p.deadband else (1 if debug.turn > 0 else -1)
        reversal = False
        if self._last_force is not None:
            reversal = abs(_turn(self._last_force, debug.force)) > 0.75 * np.pi
        self._last_force = debug.force.copy()
        self._sides.append(side)
        self._reversals.append(reversal)
        sides = [s for s in self._sides if s != 0]
        flips = sum(1 for a, b in zip(sides, sides[1:]) if a != b) + sum(self._reversals)
        self._stall = self._stall + 1 if debug.local_minimum else 0
        return dataclasses.replace(debug, oscillating=flips >= p.oscillation_flips,
                                   stalled=self._stall >= p.stall_steps, flips=int(flips))


class APF:
    """"APF only" (Table 2): Khatib's field, Eqs. 5.1-5.3, as a :class:`Planner`.

    The robot translates with velocity F (capped by the limits) and does not rotate (the team's
    robot translates omnidirectionally). The debug record carries the local-minimum, stall and
    oscillation flags.
    """

    def __init__(self, params: APFParams | None = None, limits: VelocityLimits | None = None,
                 name: str = "apf") -> None:
        self.params = params if params is not None else APFParams()
        self.limits = limits if limits is not None else VelocityLimits()
        self.name = name
        self.monitor = OscillationMonitor(self.params)

    def reset(self) -> None:
        self.monitor.reset()

    def step(self, scan: Scan, goal_robot: Array, velocity_robot: Array, dt: float) -> PlanResult:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"APF: dt must be a positive number of seconds, got {dt!r}")
        scan = scan.for_planning()  # unusable lines: no freer than their neighbours (omnilab.scan)
        debug = self.monitor.update(khatib_forces(goal_robot, scan, self.params))
        command: Command = limit_command(np.array([debug.velocity[0], debug.velocity[1], 0.0]), self.limits)
        return PlanResult(command=command, debug=debug)
