"""The simulator's robot: a pymunk 7 space seen from above, the omni base driven by its motors.

What is simulated, in the order of one fixed physics step ``dt`` (:meth:`World.step`):

1. The command passes :func:`omnilab.planning.base.limit_command` with the robot's own limits, so
   nothing NaN or beyond the limits ever reaches the motors (a non-finite command is a stop and
   is counted in :attr:`World.refused_commands`).
2. Acceleration limits: the body-velocity set point moves towards the command by at most
   ``max_accel dt`` (translation, as a vector) and ``max_alpha dt`` (rotation).
3. Inverse kinematics (:mod:`omnilab.robot.kinematics`) turns the set point into wheel speeds,
   clamped at ``max_wheel_speed``; each motor follows its target with a first-order lag
   ``tau dw/dt = w_target - w`` (exact discretisation ``w += (w_target - w)(1 - exp(-dt/tau))``).
4. Seeded wheel-speed noise (multiplicative, per wheel and step) gives the actual wheel speeds;
   their integral is what the encoders count. Seeded slip (the fraction of each wheel's rim
   motion the carpet does not pass on) gives the ground speeds, and the forward kinematics the
   body velocity the wheels ask for.
5. Friction with the carpet is emulated as pymunk's top-down examples do (``tank.py``): a
   kinematic "control" body moves with the velocity the wheels ask for, and a ``PivotJoint``
   (``max_bias = 0``: a pure velocity constraint) and a ``GearJoint`` tie the robot body to it
   with ``max_force``/``max_torque`` = the traction the carpet can give (``mu m g``). In free
   space the robot follows its wheels; against an obstacle the joints saturate, the wheels spin
   and the robot is stopped by the physics, not by a distance test. (Chosen over setting the body
   velocity directly because that would teleport through contacts and never let them push back.)
6. ``space.step(dt)``. Contacts between the robot and obstacles, goals and walls are recorded
   through pymunk collision handling (``Space.on_collision``): ``begin`` gives the moment and
   the approach speed, ``post_solve`` of the first step the contact point and impulse.
7. The robot footprint is checked against the red boundary lines (``|y| > boundary_y +
   boundary_offset`` for any corner) and crossings are recorded; the pose joins a short history
   (for sensor latency).

Same seed and same commands give a bit-identical trajectory (pymunk is deterministic for the
same sequence of operations; noise is drawn from one ``numpy`` Generator in a fixed order).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pymunk
from numpy.typing import NDArray

from omnilab.geometry import Pose2, box_corners
from omnilab.params import Params, ParamsError, check_nonnegative, check_positive, check_range
from omnilab.planning.base import Command, VelocityLimits, limit_command
from omnilab.planning.idwa.areas import wrap
from omnilab.robot.kinematics import OmniBase, fk_matrix, ik_matrix, wheel_angle_to_counts
from omnilab.scan import Scan, shared_line_angles
from omnilab.sim.field import Layout, exact_ranges

GRAVITY = 9.81  # m/s^2

# pymunk's own setters of the control body's velocities, called directly: assigning the attributes
# goes through pymunk's typing __setattr__ first, a few microseconds of each physics step.
_SET_VELOCITY = pymunk.Body.velocity.fset
_SET_ANGULAR_VELOCITY = pymunk.Body.angular_velocity.fset
# The planners' one angle wrapping as plain Python: called from Python on one float, numba's
# dispatch costs more than the rule (the same source; the compiled form gives the same floats).
_wrap = wrap.py_func

# pymunk collision types
CT_ROBOT = 1
CT_OBSTACLE = 2
CT_GOAL = 3
CT_WALL = 4


@dataclass(frozen=True)
class RobotParams(Params):
    """The simulated robot: body, limits, motors and their imperfections. A trial's base takes
    its limits from the run (:meth:`with_limits`); the defaults here are for a world built by hand."""

    size: float = 0.45  # m, side of the square footprint
    mass: float = 6.0  # kg (assumption: not published)
    max_speed: float = 1.0  # m/s, translational |(vx, vy)| the base accepts
    max_omega: float = 4.0  # rad/s
    max_accel: float = 1.0  # m/s^2, translational set-point rate limit
    max_alpha: float = 4.0  # rad/s^2, rotational set-point rate limit
    motor_tau: float = 0.05  # s, first-order motor time constant (0 = no lag)
    max_wheel_speed: float = 25.0  # rad/s, wheel speed at motor saturation
    wheel_noise: float = 0.0  # 1, std of the multiplicative per-step noise on each wheel's speed
    slip: float = 0.0  # 1, mean fraction of wheel rim motion lost to the carpet (0..1)
    slip_noise: float = 0.0  # 1, std of the per-step, per-wheel slip fraction
    floor_friction: float = 0.8  # 1, wheel-carpet friction coefficient mu (traction = mu m g)
    contact_friction: float = 0.3  # 1, robot-obstacle friction coefficient
    elasticity: float = 0.0  # 1, restitution of robot-obstacle impacts
    base: OmniBase = field(default_factory=OmniBase)  # wheels and drive train

    def __post_init__(self) -> None:
        for name in ("size", "mass", "max_speed", "max_omega", "max_accel", "max_alpha",
                     "max_wheel_speed", "floor_friction"):
            check_positive(name, getattr(self, name))
        for name in ("motor_tau", "wheel_noise", "slip_noise", "contact_friction"):
            check_nonnegative(name, getattr(self, name))
        check_range("slip", self.slip, 0.0, 1.0)
        check_range("elasticity", self.elasticity, 0.0, 1.0)
        if not isinstance(self.base, OmniBase):
            raise ParamsError(f"base must be an OmniBase, got {type(self.base).__name__}")

    @property
    def limits(self) -> VelocityLimits:
        """The robot's own velocity limits (what reaches the motors at most)."""
        return VelocityLimits(self.max_speed, self.max_omega, self.max_accel, self.max_alpha)

    def with_limits(self, limits: VelocityLimits) -> RobotParams:
        """This robot with the base limits ``limits`` (a run's ``limits``: what the run file says
        the base accepts and how fast it accelerates); body, motors and carpet unchanged."""
        if not isinstance(limits, VelocityLimits):
            raise TypeError(f"limits must be a VelocityLimits, got {type(limits).__name__}")
        return self.replace(max_speed=limits.max_speed, max_omega=limits.max_omega,
                            max_accel=limits.max_accel, max_alpha=limits.max_alpha)

    @property
    def traction_force(self) -> float:
        """N, the most the carpet can push the robot (mu m g)."""
        return self.floor_friction * self.mass * GRAVITY

    @property
    def traction_torque(self) -> float:
        """N m, the most the carpet can turn the robot (traction at the wheel radius)."""
        return self.traction_force * self.base.base_radius


@dataclass(frozen=True)
class WorldParams(Params):
    """The physics and bookkeeping of the simulated field."""

    dt: float = 0.005  # s, fixed physics step
    walls: bool = True  # physical walls at the carpet edge
    goals: bool = True  # goals as static boxes
    boundary_offset: float = 0.0  # m, limit beyond the red line centre (-line_width/2 = touching it)
    history: float = 1.0  # s, pose history kept (sensor latency up to this)
    iterations: int = 10  # pymunk solver iterations
    collision_slop: float = 0.0005  # m, allowed overlap of shapes

    def __post_init__(self) -> None:
        check_range("dt", self.dt, 0.0005, 0.02)
        check_range("boundary_offset", self.boundary_offset, -1.0, 1.0)
        check_nonnegative("history", self.history)
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) or self.iterations < 1:
            raise ParamsError(f"iterations must be a positive integer, got {self.iterations!r}")
        check_positive("collision_slop", self.collision_slop)


@dataclass(frozen=True)
class Contact:
    """A touch between the robot and something solid, from pymunk's collision handling."""

    time: float  # s, end of the physics step in which the touch began
    point: NDArray[np.float64]  # (2,) m, world contact point
    impulse: float  # N s, magnitude of the impulse in the first step of the touch
    obstacle: int  # index into layout.centers; -1 = not an obstacle
    kind: str = "obstacle"  # "obstacle" | "goal" | "wall"
    speed: float = 0.0  # m/s, robot speed just before the touch


@dataclass(frozen=True)
class BoundaryCrossing:
    """The robot footprint went beyond a red boundary line."""

    time: float  # s
    side: int  # +1 = the line at +boundary_y (left of travel), -1 = the one at -boundary_y
    pose: Pose2  # robot pose at that moment


class World:
    """The challenge field with the robot in a pymunk space (see the module docstring)."""

    def __init__(
        self,
        layout: Layout,
        robot: RobotParams = RobotParams(),  # noqa: B008 (frozen)
        params: WorldParams = WorldParams(),  # noqa: B008 (frozen)
        start: Pose2 | None = None,
        seed: int | None = None,
    ) -> None:
        if not isinstance(layout, Layout):
            raise TypeError(f"layout must be a Layout, got {type(layout).__name__}")
        self.layout = layout
        self.robot = robot
        self.params = params
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        fs = layout.field
        self.start = start if start is not None else Pose2(fs.start_x, 0.0, 0.0)
        self._limits = robot.limits
        self._ik_rows = tuple(tuple(float(x) for x in row) for row in ik_matrix(robot.base))
        self._fk_cols = tuple(zip(*(tuple(float(x) for x in row) for row in fk_matrix(robot.base))))
        self._tau_gain = 1.0 if robot.motor_tau == 0 else -math.expm1(-params.dt / robot.motor_tau)
        self._half = robot.size / 2
        self._local_corners = box_corners(np.zeros(2), np.array([robot.size, robot.size]), 0.0)[0]
        self._limit_y = fs.boundary_y + params.boundary_offset

        start_corners = self.start.to_world(self._local_corners)
        if layout.n and _overlaps(start_corners, layout.corners()):
            raise ValueError(f"start pose {self.start} overlaps an obstacle")

        self.space = space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.iterations = params.iterations
        space.collision_slop = params.collision_slop

        moment = pymunk.moment_for_box(robot.mass, (robot.size, robot.size))
        self.body = pymunk.Body(robot.mass, moment)
        self.body.position = (self.start.x, self.start.y)
        self.body.angle = self.start.theta
        shape = pymunk.Poly.create_box(self.body, (robot.size, robot.size))
        shape.friction = robot.contact_friction
        shape.elasticity = robot.elasticity
        shape.collision_type = CT_ROBOT
        self.control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.control.position = self.body.position
        pivot = pymunk.PivotJoint(self.control, self.body, (0.0, 0.0), (0.0, 0.0))
        pivot.max_bias = 0.0  # velocity constraint only: this is friction, not a spring
        pivot.max_force = robot.traction_force
        gear = pymunk.GearJoint(self.control, self.body, 0.0, 1.0)
        gear.max_bias = 0.0
        gear.max_force = robot.traction_torque
        space.add(self.body, shape, self.control, pivot, gear)

        self._kind: dict[pymunk.Shape, tuple[str, int]] = {}
        for i, corners in enumerate(layout.corners()):
            self._add_static(pymunk.Poly(space.static_body, [tuple(p) for p in corners]), CT_OBSTACLE, "obstacle", i)
        if params.goals:
            for _colour, centre, size, _h in fs.goal_boxes():
                c = box_corners(centre, size, 0.0)[0]
                self._add_static(pymunk.Poly(space.static_body, [tuple(p) for p in c]), CT_GOAL, "goal", -1)
        if params.walls:
            hx, hy = fs.carpet_length / 2, fs.carpet_width / 2
            pts = ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))
            for a, b in zip(pts, pts[1:] + pts[:1]):
                self._add_static(pymunk.Segment(space.static_body, a, b, 0.01), CT_WALL, "wall", -1)
        for ct in (CT_OBSTACLE, CT_GOAL, CT_WALL):
            space.on_collision(CT_ROBOT, ct, begin=self._on_begin, post_solve=self._on_post_solve,
                               separate=self._on_separate)

        self._contacts: list[Contact] = []
        self._touching: dict[pymunk.Shape, float] = {}  # shape -> approach speed at begin
        self._crossings: list[BoundaryCrossing] = []
        self._outside = self._footprint_outside(self.start.y, self.start.theta)
        self._steps = 0
        n_w = robot.base.n_wheels
        self._setpoint = (0.0, 0.0, 0.0)  # body velocity after the acceleration limits
        self._motor = [0.0] * n_w  # rad/s, motor (wheel) speeds after the lag
        self._wheel = [0.0] * n_w  # rad/s, actual wheel speeds (with noise, before slip)
        self._wheel_angle = [0.0] * n_w  # rad, integrated actual wheel rotation
        self._last_in: Command | None = None
        self._last_cmd = Command()
        self.refused_commands = 0
        n_hist = int(math.ceil(params.history / params.dt)) + 2
        self._history: deque[tuple[float, float, float, float]] = deque(maxlen=n_hist)
        self._history.append((0.0, self.start.x, self.start.y, self.start.theta))

    def _add_static(self, shape: pymunk.Shape, ct: int, kind: str, index: int) -> None:
        shape.collision_type = ct
        shape.friction = self.robot.contact_friction
        shape.elasticity = self.robot.elasticity
        self.space.add(shape)
        self._kind[shape] = (kind, index)

    # --- pymunk collision callbacks -----------------------------------------------------------
    def _other(self, arbiter: pymunk.Arbiter) -> pymunk.Shape:
        a, b = arbiter.shapes
        return b if a.collision_type == CT_ROBOT else a

    def _on_begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self._touching[self._other(arbiter)] = float(self.body.velocity.length)

    def _on_post_solve(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        if not arbiter.is_first_contact:
            return
        other = self._other(arbiter)
        pts = arbiter.contact_point_set.points
        if pts:
            p = np.mean([[(c.point_a.x + c.point_b.x) / 2, (c.point_a.y + c.point_b.y) / 2] for c in pts], axis=0)
        else:  # pragma: no cover - pymunk always reports a point on a first contact
            p = np.array(self.body.position)
        p.setflags(write=False)
        kind, index = self._kind.get(other, ("unknown", -1))
        self._contacts.append(Contact(
            time=(self._steps + 1) * self.params.dt, point=p, impulse=float(arbiter.total_impulse.length),
            obstacle=index, kind=kind, speed=self._touching.get(other, 0.0)))

    def _on_separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self._touching.pop(self._other(arbiter), None)

    # --- stepping -----------------------------------------------------------------------------
    def _motor_command(self, command: Command | NDArray[np.float64]) -> Command:
        if command is self._last_in:
            return self._last_cmd
        if isinstance(command, Command):
            lim = self._limits
            if math.hypot(command.vx, command.vy) <= lim.max_speed and abs(command.omega) <= lim.max_omega:
                cmd = command  # finite (a Command is) and within the limits: limit_command is a no-op
            else:
                cmd = limit_command(command, lim)
        else:
            a = np.asarray(command, dtype=float).reshape(-1)
            if a.shape != (3,):
                raise ValueError(f"command must be a Command or 3 numbers (vx, vy, omega), got shape {a.shape}")
            if not np.all(np.isfinite(a)):
                self.refused_commands += 1
            cmd = limit_command(a, self._limits)
            self._last_in, self._last_cmd = None, cmd
            return cmd
        self._last_in, self._last_cmd = command, cmd
        return cmd

    def step(self, command: Command | NDArray[np.float64]) -> None:
        """Advance ONE fixed physics step ``dt`` with ``command`` (robot frame) held."""
        r, dt = self.robot, self.params.dt
        c = self._motor_command(command)
        sp = self._setpoint
        # acceleration limits on the set point
        dvx, dvy = c.vx - sp[0], c.vy - sp[1]
        dv = math.hypot(dvx, dvy)
        lim = r.max_accel * dt
        if dv > lim:
            dvx, dvy = dvx * lim / dv, dvy * lim / dv
        lim_w = r.max_alpha * dt
        sx, sy = sp[0] + dvx, sp[1] + dvy
        sw = sp[2] + min(max(c.omega - sp[2], -lim_w), lim_w)
        self._setpoint = sp = (sx, sy, sw)
        # Per wheel (W = 3 scalars: plain floats are faster than numpy on such tiny vectors).
        # motors: inverse kinematics, saturation, first-order lag
        wmax, gain = r.max_wheel_speed, self._tau_gain
        motor = [m + (min(max(a * sx + b * sy + e * sw, -wmax), wmax) - m) * gain
                 for (a, b, e), m in zip(self._ik_rows, self._motor)]
        self._motor = motor
        wheel = motor
        if r.wheel_noise > 0:
            noise = self.rng.standard_normal(len(motor)).tolist()
            wheel = [w * (1.0 + r.wheel_noise * n) for w, n in zip(motor, noise)]
        # The wheels turn while the body moves: pymunk moves the body in this step with the velocity
        # solved in the previous one, so the encoders count the previous step's wheel speeds now.
        self._wheel_angle = [q + w * dt for q, w in zip(self._wheel_angle, self._wheel)]
        self._wheel = wheel
        if r.slip_noise > 0:
            noise = self.rng.standard_normal(len(wheel)).tolist()
            wheel = [w * (1.0 - min(max(r.slip + r.slip_noise * n, 0.0), 1.0)) for w, n in zip(wheel, noise)]
        elif r.slip > 0:
            wheel = [w * (1.0 - r.slip) for w in wheel]
        # forward kinematics: the body velocity the wheels ask for (robot frame)
        # (accumulated from 0.0 in wheel order: the same floats as sum() over each row)
        vx = vy = vw = 0.0
        for (fx, fy, fw), w in zip(self._fk_cols, wheel):
            vx += fx * w
            vy += fy * w
            vw += fw * w
        # pymunk integrates positions with the velocity solved in the previous step (semi-implicit
        # Euler), so the velocity set now moves the body while it turns from angle + w_now dt to
        # angle + (w_now + w_new) dt: rotate by the middle of that interval (body-fixed v on an arc).
        th = self.body.angle + dt * (self.body.angular_velocity + 0.5 * vw)
        co, si = math.cos(th), math.sin(th)
        _SET_VELOCITY(self.control, (co * vx - si * vy, si * vx + co * vy))  # = control.velocity = ...
        _SET_ANGULAR_VELOCITY(self.control, vw)
        self.space.step(dt)
        self._steps += 1
        self._after_step()

    def advance(self, command: Command | NDArray[np.float64], duration: float) -> int:
        """Step with ``command`` held for ``duration`` s (rounded to whole steps); returns the
        number of steps taken."""
        if not (math.isfinite(duration) and duration >= 0):
            raise ValueError(f"duration must be a finite number >= 0, got {duration!r}")
        n = int(round(duration / self.params.dt))
        for _ in range(n):
            self.step(command)
        return n

    def _after_step(self) -> None:
        x, y = self.body.position
        th = self.body.angle
        self._history.append((self.time, x, y, th))
        outside = self._footprint_outside(y, th)
        if outside and not self._outside:
            self._crossings.append(BoundaryCrossing(self.time, outside, self.pose))
        self._outside = outside

    def _footprint_outside(self, y: float, th: float) -> int:
        """+1/-1 when a footprint corner lies beyond the line at +-boundary_y, 0 inside."""
        # max |y offset| of a square's corners = half (|sin| + |cos|) * side
        ext = self._half * (abs(math.sin(th)) + abs(math.cos(th)))
        if y + ext > self._limit_y:
            return 1
        if y - ext < -self._limit_y:
            return -1
        return 0

    # --- state --------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """s, simulated time (whole steps times dt)."""
        return self._steps * self.params.dt

    @property
    def step_count(self) -> int:
        return self._steps

    @property
    def pose(self) -> Pose2:
        """True robot pose in the world frame (heading wrapped to [-pi, pi))."""
        p = self.body.position
        return Pose2(p.x, p.y, _wrap(self.body.angle))

    @property
    def velocity_world(self) -> NDArray[np.float64]:
        """(3,) true (vx m/s, vy m/s, omega rad/s) in the world frame."""
        v = self.body.velocity
        return np.array([v.x, v.y, self.body.angular_velocity])

    @property
    def velocity_robot(self) -> NDArray[np.float64]:
        """(3,) true (vx m/s, vy m/s, omega rad/s) in the robot frame (the velocity pymunk moves
        the body with during the next step, in the frame at the middle of that step)."""
        v = self.body.velocity
        th = self.body.angle + 0.5 * self.params.dt * self.body.angular_velocity  # see step()
        co, si = math.cos(th), math.sin(th)
        return np.array([co * v.x + si * v.y, -si * v.x + co * v.y, self.body.angular_velocity])

    @property
    def setpoint(self) -> NDArray[np.float64]:
        """(3,) body-velocity set point after the acceleration limits (robot frame)."""
        return np.array(self._setpoint)

    @property
    def command(self) -> Command:
        """The last command after limiting: what the motors were asked for."""
        return self._last_cmd

    @property
    def motor_speeds(self) -> NDArray[np.float64]:
        """(W,) rad/s, wheel speeds the motors deliver (after the lag, before noise)."""
        return np.array(self._motor)

    @property
    def wheel_speeds(self) -> NDArray[np.float64]:
        """(W,) rad/s, actual wheel speeds (with noise; before slip)."""
        return np.array(self._wheel, dtype=float)

    @property
    def wheel_angles(self) -> NDArray[np.float64]:
        """(W,) rad, integrated wheel rotation since the start."""
        return np.array(self._wheel_angle)

    @property
    def encoder_counts(self) -> NDArray[np.int64]:
        """(W,) cumulative encoder counts (integers) of the wheel rotation."""
        return wheel_angle_to_counts(self.robot.base, np.array(self._wheel_angle))

    @property
    def yaw(self) -> float:
        """rad, true heading, not wrapped (what an ideal IMU integrates)."""
        return float(self.body.angle)

    @property
    def yaw_rate(self) -> float:
        """rad/s, true angular velocity (what an ideal gyro measures)."""
        return float(self.body.angular_velocity)

    @property
    def contacts(self) -> tuple[Contact, ...]:
        """Every touch recorded so far, in order."""
        return tuple(self._contacts)

    @property
    def touched(self) -> bool:
        """Has the robot touched anything solid yet? (``bool(contacts)`` without the tuple.)"""
        return bool(self._contacts)

    @property
    def in_contact(self) -> bool:
        """Is the robot touching something solid right now?"""
        return bool(self._touching)

    @property
    def crossings(self) -> tuple[BoundaryCrossing, ...]:
        return tuple(self._crossings)

    @property
    def crossed_boundary(self) -> bool:
        """Has the robot footprint ever crossed a red boundary line?"""
        return bool(self._crossings) or bool(self._outside)

    @property
    def outside_boundary(self) -> bool:
        """Is the footprint beyond a boundary line right now?"""
        return bool(self._outside)

    def footprint(self) -> NDArray[np.float64]:
        """(4, 2) world corners of the robot footprint, counter-clockwise."""
        return self.pose.to_world(self._local_corners)

    def pose_at(self, time: float) -> Pose2:
        """True pose at the latest recorded step at or before ``time`` s (the oldest kept when
        ``time`` lies before the history)."""
        eps = 1e-9 * max(1.0, abs(time))
        chosen = self._history[0]
        for h in reversed(self._history):
            if h[0] <= time + eps:
                chosen = h
                break
        return Pose2(chosen[1], chosen[2], _wrap(chosen[3]))

    def history_time(self, time: float) -> float:
        """Time s of the history entry :meth:`pose_at` returns for ``time``."""
        eps = 1e-9 * max(1.0, abs(time))
        for h in reversed(self._history):
            if h[0] <= time + eps:
                return h[0]
        return self._history[0][0]

    def scan(self, n_lines: int = 120, max_range: float = 4.0) -> Scan:
        """Exact ray cast from the current true pose (no noise): obstacle and boundary ranges."""
        ranges, boundary = exact_ranges(self.layout, self.pose, shared_line_angles(n_lines), max_range)
        return Scan.cast(ranges, boundary, max_range, self.time)


def _overlaps(square: NDArray[np.float64], boxes: NDArray[np.float64]) -> bool:
    """Does the convex quadrilateral ``square`` (4, 2) overlap any of ``boxes`` (M, 4, 2)?
    Separating-axis test."""
    for poly_set in (square[None], boxes):
        edges = np.roll(poly_set, -1, axis=-2) - poly_set
        normals = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)  # (P, 4, 2)
        normals = np.broadcast_to(normals, (boxes.shape[0], 4, 2))
        pa = np.einsum("mkd,jd->mkj", normals, square)
        pb = np.einsum("mkd,mjd->mkj", normals, boxes)
        sep = (pa.min(-1) >= pb.max(-1)) | (pb.min(-1) >= pa.max(-1))
        if poly_set is boxes:
            separated_b = sep.any(-1)
        else:
            separated_a = sep.any(-1)
    return bool(np.any(~(separated_a | separated_b)))
