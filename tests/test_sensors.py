"""Simulated sensors: noise statistics, dropout rate, latency returning the old pose's scan
exactly, and odometry that tracks a curved path without noise and drifts with it."""

import numpy as np
import pytest

from omnilab.geometry import Pose2
from omnilab.params import ParamsError
from omnilab.planning.base import Command
from omnilab.scan import Scan, line_angles
from omnilab.sim.field import Layout, exact_ranges, generate_layout
from omnilab.sim.sensors import (
    Odometry,
    OdometryParams,
    RangeSensor,
    RangeSensorParams,
    integrate_odometry,
)
from omnilab.sim.world import RobotParams, World

LAYOUT = generate_layout(21)
EMPTY = Layout(np.zeros((0, 2)), np.zeros(0))
POSE = Pose2(-1.5, 0.2, 0.3)
TRUE_R, TRUE_B = exact_ranges(LAYOUT, POSE, line_angles(120), 4.0)


def test_noise_free_sensor_is_the_exact_ray_cast() -> None:
    scan = RangeSensor().measure((LAYOUT, POSE, 2.0))
    assert isinstance(scan, Scan) and scan.n == 120
    np.testing.assert_array_equal(scan.ranges, TRUE_R)
    np.testing.assert_array_equal(scan.boundary, TRUE_B)
    np.testing.assert_array_equal(scan.angles, line_angles(120))
    assert scan.time == 2.0


def test_noise_has_the_requested_statistics() -> None:
    sensor = RangeSensor(RangeSensorParams(noise_std=0.05, seed=1))
    scans = [sensor.measure((LAYOUT, POSE, 0.0)) for _ in range(200)]
    r = np.stack([s.ranges for s in scans])
    assert np.all(np.isinf(r[:, ~np.isfinite(TRUE_R)]))  # nothing seen stays nothing seen
    near = TRUE_R < 3.5  # well inside max_range, so noise never pushes a hit beyond it
    assert near.sum() > 10
    err = (r[:, near] - TRUE_R[near]).ravel()
    assert abs(err.mean()) < 4 * 0.05 / np.sqrt(err.size)
    assert err.std() == pytest.approx(0.05, rel=0.05)
    b = np.stack([s.boundary for s in scans])
    nb = TRUE_B < 3.5
    assert nb.sum() > 10
    assert (b[:, nb] - TRUE_B[nb]).std() == pytest.approx(0.05, rel=0.1)


@pytest.mark.parametrize("p", [0.0, 0.3, 1.0])
def test_dropout_rate(p: float) -> None:
    sensor = RangeSensor(RangeSensorParams(dropout=p, seed=2))
    n = 100
    dropped = np.stack([np.isinf(sensor.measure((LAYOUT, POSE, 0.0)).ranges) for _ in range(n)])
    finite = np.isfinite(TRUE_R)
    rate = dropped[:, finite].mean()
    sigma = np.sqrt(p * (1 - p) / (n * finite.sum()))
    assert abs(rate - p) <= 4 * sigma + 1e-12
    assert np.all(dropped[:, ~finite])


def test_seeded_noise_is_reproducible() -> None:
    params = RangeSensorParams(noise_std=0.02, dropout=0.1)
    a = RangeSensor(params).measure((LAYOUT, POSE, 0.0), np.random.default_rng(3))
    b = RangeSensor(params).measure((LAYOUT, POSE, 0.0), np.random.default_rng(3))
    c = RangeSensor(params).measure((LAYOUT, POSE, 0.0), np.random.default_rng(4))
    np.testing.assert_array_equal(a.ranges, b.ranges)
    assert not np.array_equal(a.ranges, c.ranges)


def test_latency_returns_the_old_poses_scan_exactly_from_a_world() -> None:
    world = World(LAYOUT, seed=0)
    sensor = RangeSensor(RangeSensorParams(latency=0.1))
    poses = {}
    for _ in range(60):
        world.step(Command(0.3, 0.1, 0.4))
        poses[world.step_count] = world.pose  # recorded here, independently of the world
    scan = sensor.measure(world)
    old = poses[world.step_count - 20]  # 0.1 s = 20 steps of 5 ms ago
    r, b = exact_ranges(LAYOUT, old, line_angles(120), 4.0)
    np.testing.assert_array_equal(scan.ranges, r)
    np.testing.assert_array_equal(scan.boundary, b)
    assert scan.time == pytest.approx(world.time - 0.1)
    assert not np.array_equal(scan.ranges, world.scan().ranges)  # the robot has moved since


def test_latency_with_poses_given_by_the_caller() -> None:
    sensor = RangeSensor(RangeSensorParams(latency=0.2))
    poses = [Pose2(-2.0 + 0.05 * k, 0.01 * k, 0.02 * k) for k in range(20)]
    scans = [sensor.measure((LAYOUT, p, 0.1 * k)) for k, p in enumerate(poses)]
    for k in (2, 10, 19):
        r, _ = exact_ranges(LAYOUT, poses[k - 2], line_angles(120), 4.0)
        np.testing.assert_array_equal(scans[k].ranges, r)
        assert scans[k].time == pytest.approx(0.1 * (k - 2))
    # before a full latency has passed it reports the oldest pose it has
    r0, _ = exact_ranges(LAYOUT, poses[0], line_angles(120), 4.0)
    np.testing.assert_array_equal(scans[1].ranges, r0)


def test_bad_sensor_input_is_named() -> None:
    with pytest.raises(ParamsError, match="dropout"):
        RangeSensorParams(dropout=1.5)
    with pytest.raises(ParamsError, match="n_lines"):
        RangeSensorParams(n_lines=2)
    with pytest.raises(TypeError, match="World"):
        RangeSensor().measure("nope")  # type: ignore[arg-type]


def _curve(t: float) -> Command:
    return Command(0.3 * np.cos(0.3 * t), 0.15, 0.6 * np.sin(0.5 * t))


def _weave(t: float) -> Command:
    return Command(0.3, 0.1 * np.sin(0.5 * t), 0.4 * np.sin(0.5 * t))


def _drive(world: World, odo: Odometry, seconds: float, path=_curve, period: float = 0.02) -> list[float]:
    errors = []
    for k in range(int(round(seconds / period))):
        world.advance(path(k * period), period)
        est = odo.update(world)
        errors.append(float(np.hypot(est.x - world.pose.x, est.y - world.pose.y)))
    return errors


def test_noise_free_odometry_tracks_a_curved_path() -> None:
    world = World(EMPTY, start=Pose2(-2.0, -0.5, 0.0))
    odo = Odometry(world)
    errors = _drive(world, odo, 8.0)
    travelled = 8.0 * 0.3
    assert abs(world.pose.theta) > 0.3 and travelled > 2  # a real curve
    assert max(errors) < 1e-4  # 0.1 mm: only the encoder quantisation (6 um per count) is left
    assert odo.pose.theta == pytest.approx(world.pose.theta, abs=1e-9)


def test_noise_makes_odometry_drift_and_drift_grows() -> None:
    finals, earlies = [], []
    for seed in range(6):
        world = World(EMPTY, RobotParams(wheel_noise=0.02, slip_noise=0.03), start=Pose2(-2.0, -0.5, 0.0), seed=seed)
        odo = Odometry(world, OdometryParams(count_noise=3.0, yaw_random_walk=0.01, gyro_bias_std=0.005, seed=seed))
        errors = _drive(world, odo, 12.0, _weave)
        earlies.append(errors[100])  # after 2 s
        finals.append(errors[-1])  # after 12 s
    assert np.median(finals) > 2e-2  # centimetres, against < 0.1 mm without noise
    assert np.median(finals) > 3 * np.median(earlies)


def test_slip_makes_encoders_overestimate_the_distance() -> None:
    """The encoders count wheel rotation; a slip fraction s moves the body (1 - s) of that."""
    world = World(EMPTY, RobotParams(slip=0.1), start=Pose2(-2.0, 0.0, 0.0))
    odo = Odometry(world)
    for _ in range(150):
        world.advance(Command(0.4, 0.0, 0.0), 0.03)
        odo.update(world)
    true_d = world.pose.x + 2.0
    assert true_d > 1.0
    assert (odo.pose.x + 2.0) * 0.9 == pytest.approx(true_d, rel=1e-3)


def test_gyro_bias_turns_the_heading_estimate_linearly() -> None:
    world = World(EMPTY, start=Pose2(0.0, 0.0, 0.0))
    odo = Odometry(world, OdometryParams(gyro_bias_std=0.01, seed=9))
    for _ in range(50):
        world.advance(Command(0.0, 0.0, 0.0), 0.1)
        odo.update(world)
    assert odo.gyro_bias != 0.0
    assert odo.imu_yaw == pytest.approx(odo.gyro_bias * 5.0, rel=1e-9)


def test_pushing_against_an_obstacle_fools_the_encoders() -> None:
    world = World(Layout(np.array([[0.0, 0.0]]), np.zeros(1)), start=Pose2(-0.6, 0.0, 0.0))
    odo = Odometry(world)
    for _ in range(100):
        world.advance(Command(0.3, 0.0, 0.0), 0.02)
        odo.update(world)
    assert world.contacts and world.pose.x < -0.44
    assert odo.pose.x > world.pose.x + 0.2  # the wheels kept turning


def test_integrate_odometry_by_hand() -> None:
    # a quarter turn of wheel rotation that means 0.1 m forward, heading held by the IMU at +90
    from omnilab.robot.kinematics import OmniBase, body_to_wheels

    base = OmniBase()
    d = body_to_wheels(base, np.array([0.1, 0.0, 0.0]))
    p = integrate_odometry(Pose2(1.0, 2.0, np.pi / 2), d, 0.0, base)
    assert (p.x, p.y, p.theta) == pytest.approx((1.0, 2.1, np.pi / 2))
