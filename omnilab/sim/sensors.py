"""Simulated sensors: an exact range sensor (scan lines without images) and odometry + IMU.

:class:`RangeSensor` ray-casts the field from the robot along the vision's scan lines
(:func:`omnilab.scan.line_angles`) with :func:`omnilab.sim.field.exact_ranges` and returns the
same :class:`~omnilab.scan.Scan` the vision stage returns, with optional seeded Gaussian range
noise, dropout (a line reports nothing) and latency (the scan of the pose ``latency`` s ago,
stamped with that capture time).

:class:`Odometry` integrates the wheel encoders (integer counts through the forward kinematics)
and an IMU gyro into an estimated :class:`~omnilab.geometry.Pose2`, as the real robot does:
quantised counts with optional count noise; an IMU yaw that integrates the gyro internally (at
the physics rate, as a real IMU does) with an angle random walk and a constant gyro bias. Encoders
count wheel rotation, so slip and wheels spinning against an obstacle make it drift.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from omnilab.geometry import Pose2
from omnilab.params import Params, ParamsError, check_nonnegative, check_positive, check_range
from omnilab.robot.kinematics import OmniBase, counts_to_wheel_angle, fk_matrix
from omnilab.scan import Scan, line_angles
from omnilab.sim.field import Layout, exact_ranges
from omnilab.sim.world import World


@dataclass(frozen=True)
class RangeSensorParams(Params):
    """The exact range sensor and its imperfections."""

    n_lines: int = 120  # scan lines (the team's 120, 3 degrees apart)
    max_range: float = 4.0  # m
    noise_std: float = 0.0  # m, std of Gaussian noise added to every finite range
    dropout: float = 0.0  # 1, probability that a line reports nothing (inf)
    latency: float = 0.0  # s, age of the pose the scan is taken from
    seed: int | None = None  # seed of the sensor's own generator (used when measure gets no rng)

    def __post_init__(self) -> None:
        if isinstance(self.n_lines, bool) or not isinstance(self.n_lines, int) or self.n_lines < 4:
            raise ParamsError(f"n_lines must be an integer >= 4, got {self.n_lines!r}")
        check_positive("max_range", self.max_range)
        check_nonnegative("noise_std", self.noise_std)
        check_range("dropout", self.dropout, 0.0, 1.0)
        check_nonnegative("latency", self.latency)


def corrupt_ranges(
    ranges: NDArray[np.float64], boundary: NDArray[np.float64], noise_std: float, dropout: float,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Add Gaussian noise (m) to the finite ranges (clipped at 0) and drop lines with
    probability ``dropout`` (both obstacle and boundary become inf).

    Returns (ranges (N,), boundary (N,), dropped (N,) bool). Draws exactly 2N normals (when
    noise_std > 0) and N uniforms (when dropout > 0), so streams stay aligned.
    """
    r = np.array(ranges, dtype=float)
    b = np.array(boundary, dtype=float)
    n = r.shape[0]
    if noise_std > 0:
        e = rng.standard_normal((2, n)) * noise_std
        r = np.where(np.isfinite(r), np.maximum(r + e[0], 0.0), r)
        b = np.where(np.isfinite(b), np.maximum(b + e[1], 0.0), b)
    dropped = np.zeros(n, dtype=bool)
    if dropout > 0:
        dropped = rng.random(n) < dropout
        r[dropped] = np.inf
        b[dropped] = np.inf
    return r, b, dropped


class RangeSensor:
    """Exact ray cast along the scan lines, with seeded noise, dropout and latency.

    ``measure(world)`` uses the world's pose history; ``measure((layout, pose, time))`` keeps its
    own history of the poses it was given (so latency works for any source of poses).
    """

    def __init__(self, params: RangeSensorParams = RangeSensorParams()) -> None:  # noqa: B008 (frozen)
        self.params = params
        self.angles = line_angles(params.n_lines)
        self.rng = np.random.default_rng(params.seed)
        self._history: deque[tuple[float, Pose2]] = deque(maxlen=4096)
        self.last_dropped: NDArray[np.bool_] = np.zeros(params.n_lines, dtype=bool)

    def _pose_at(self, pose: Pose2, time: float) -> tuple[Pose2, float]:
        lat = self.params.latency
        if lat == 0:
            return pose, time
        while self._history and self._history[-1][0] > time:  # time went back: a new run
            self._history.clear()
        self._history.append((time, pose))
        target = time - lat
        eps = 1e-9 * max(1.0, abs(target))
        while len(self._history) > 1 and self._history[1][0] <= target + eps:
            self._history.popleft()
        return self._history[0][1], self._history[0][0]

    def measure(
        self, source: World | tuple[Layout, Pose2, float], rng: np.random.Generator | None = None
    ) -> Scan:
        """A scan of ``source`` (a :class:`World`, or ``(layout, pose, time)``); its ``time`` is
        the capture time (now minus the latency, or the oldest pose kept)."""
        p = self.params
        if isinstance(source, World):
            layout = source.layout
            t_cap = source.history_time(source.time - p.latency)
            pose = source.pose_at(source.time - p.latency)
        else:
            try:
                layout, pose_now, time = source
            except (TypeError, ValueError):
                raise TypeError("source must be a World or a (layout, pose, time) tuple") from None
            if not isinstance(layout, Layout) or not isinstance(pose_now, Pose2):
                raise TypeError("source must be a World or a (layout: Layout, pose: Pose2, time: float) tuple")
            pose, t_cap = self._pose_at(pose_now, float(time))
        ranges, boundary = exact_ranges(layout, pose, self.angles, p.max_range)
        ranges, boundary, self.last_dropped = corrupt_ranges(
            ranges, boundary, p.noise_std, p.dropout, rng if rng is not None else self.rng)
        return Scan(angles=self.angles, ranges=ranges, boundary=boundary, max_range=p.max_range, time=t_cap)


@dataclass(frozen=True)
class OdometryParams(Params):
    """Wheel-encoder and IMU imperfections."""

    count_noise: float = 0.0  # counts, std of Gaussian noise on each encoder's counts per period
    yaw_random_walk: float = 0.0  # rad/sqrt(s), angle random walk of the IMU yaw (gyro white noise)
    gyro_bias_std: float = 0.0  # rad/s, std of the constant gyro bias drawn at start
    use_imu_yaw: bool = True  # heading from the IMU (True) or from the wheels (False)
    seed: int | None = None  # seed of the odometry's generator

    def __post_init__(self) -> None:
        check_nonnegative("count_noise", self.count_noise)
        check_nonnegative("yaw_random_walk", self.yaw_random_walk)
        check_nonnegative("gyro_bias_std", self.gyro_bias_std)


def integrate_odometry(
    pose: Pose2, d_wheel: NDArray[np.float64], d_yaw: float | None, base: OmniBase
) -> Pose2:
    """One dead-reckoning update.

    ``d_wheel`` (W,) rad of wheel rotation in the period, through the forward kinematics, is the
    body displacement (dx, dy, dtheta) in the robot frame; ``d_yaw`` (rad) from the IMU replaces
    dtheta when given. The translation is turned by the mid-period heading (second order).
    """
    d = fk_matrix(base) @ np.asarray(d_wheel, dtype=float)
    dth = float(d[2]) if d_yaw is None else float(d_yaw)
    mid = pose.theta + dth / 2
    co, si = math.cos(mid), math.sin(mid)
    th = (pose.theta + dth + math.pi) % (2 * math.pi) - math.pi
    return Pose2(float(pose.x + co * d[0] - si * d[1]), float(pose.y + si * d[0] + co * d[1]), th)


class Odometry:
    """Dead reckoning from the world's encoder counts and a gyro, with seeded noise.

    Call :meth:`update` once per control period (any number of physics steps apart). The IMU
    yaw is the true heading change plus ``bias * dt`` plus a random walk of std
    ``yaw_random_walk * sqrt(dt)`` per period.
    """

    def __init__(self, world: World, params: OdometryParams = OdometryParams(),  # noqa: B008 (frozen)
                 start: Pose2 | None = None) -> None:
        self.params = params
        self.base = world.robot.base
        self.rng = np.random.default_rng(params.seed)
        self.gyro_bias = float(self.rng.standard_normal() * params.gyro_bias_std) if params.gyro_bias_std > 0 else 0.0
        self.pose = start if start is not None else world.pose
        self._counts = world.encoder_counts.astype(np.float64)
        self._time = world.time
        self._true_yaw = world.yaw
        self.imu_yaw = self.pose.theta  # rad, IMU heading estimate (unwrapped)
        self.velocity_robot = np.zeros(3)  # (3,) believed (vx, vy m/s, omega rad/s) over the last period

    def update(self, world: World) -> Pose2:
        """Read the encoders and the gyro now; returns the new estimated pose (world frame)."""
        p = self.params
        counts = world.encoder_counts.astype(np.float64)
        dc = counts - self._counts
        self._counts = counts
        if p.count_noise > 0:
            dc = dc + np.round(self.rng.standard_normal(dc.shape[0]) * p.count_noise)
        dt = world.time - self._time
        self._time = world.time
        yaw = world.yaw
        d_yaw = yaw - self._true_yaw + self.gyro_bias * dt
        self._true_yaw = yaw
        if p.yaw_random_walk > 0:
            d_yaw += float(self.rng.standard_normal()) * p.yaw_random_walk * math.sqrt(max(dt, 0.0))
        self.imu_yaw += d_yaw
        d_wheel = counts_to_wheel_angle(self.base, dc)
        self.pose = integrate_odometry(self.pose, d_wheel, d_yaw if p.use_imu_yaw else None, self.base)
        if dt > 0:  # the mean body velocity of the period, as the encoders and the gyro saw it
            v = fk_matrix(self.base) @ d_wheel / dt
            self.velocity_robot = np.array([v[0], v[1], d_yaw / dt if p.use_imu_yaw else v[2]])
        return self.pose
