"""The pymunk world against independent answers: momentum balance of a staged crash, geometry of
the obstacle face, closed-form first-order and ramp responses, pymunk's own segment queries,
the footprint's corners, and bit-identical reruns in another process."""

import subprocess
import sys

import numpy as np
import pymunk
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from omnilab.geometry import Pose2, box_corners
from omnilab.params import ParamsError
from omnilab.planning.base import Command
from omnilab.robot.kinematics import body_to_wheels
from omnilab.scan import line_angles
from omnilab.sim.field import Layout, generate_layout
from omnilab.sim.world import CT_OBSTACLE, RobotParams, World, WorldParams

EMPTY = Layout(np.zeros((0, 2)), np.zeros(0))
ONE_BOX = Layout(np.array([[0.0, 0.0]]), np.zeros(1))
DT = WorldParams().dt


def front_x(pose: Pose2, size: float = 0.45) -> float:
    return float(box_corners(pose.xy, np.array([size, size]), pose.theta)[0, :, 0].max())


def test_staged_crash_is_detected_where_and_when_and_stops_the_robot() -> None:
    robot = RobotParams()
    world = World(ONE_BOX, robot, start=Pose2(-1.0, 0.0, 0.0))
    fronts = []
    while not world.contacts and world.time < 5.0:
        world.step(Command(0.5, 0.0, 0.0))
        fronts.append(front_x(world.pose))
    assert len(world.contacts) == 1
    c = world.contacts[0]
    assert (c.kind, c.obstacle) == ("obstacle", 0)
    # where: on the obstacle's face x = -0.225, within the robot's width
    assert c.point[0] == pytest.approx(-0.225, abs=2e-3)
    assert abs(c.point[1]) <= 0.225 + 1e-6
    # when: the step in which the robot's front reached the face (geometry of the recorded path)
    first = int(np.argmax(np.asarray(fronts) >= -0.225 - WorldParams().collision_slop - 1e-9))
    assert c.time == pytest.approx((first + 1) * DT, abs=1.5 * DT)
    # how hard: an inelastic impact takes the robot's momentum m v, plus what the carpet pushes
    # through the traction limit during that step
    assert c.speed == pytest.approx(0.5, rel=1e-3)
    expected = robot.mass * 0.5 + robot.traction_force * DT
    assert c.impulse == pytest.approx(expected, rel=0.05)
    # stopped by it: the motors keep pushing for another second, the robot stays at the face
    world.advance(Command(0.5, 0.0, 0.0), 1.0)
    assert world.pose.x == pytest.approx(-0.45, abs=3e-3)
    assert abs(world.velocity_world[0]) < 1e-3
    assert world.in_contact
    assert np.abs(world.wheel_speeds[:2]).min() > 5.0  # the wheels spin on the carpet
    assert len(world.contacts) == 1  # one touch, not one per step


def test_contact_names_the_obstacle_that_was_hit() -> None:
    layout = Layout(np.array([[0.0, 1.0], [0.0, 0.0], [0.0, -1.0]]), np.zeros(3))
    world = World(layout, start=Pose2(-1.0, -1.0, 0.0))
    world.advance(Command(0.3, 0.0, 0.0), 3.0)
    assert [c.obstacle for c in world.contacts] == [2]
    np.testing.assert_allclose(world.contacts[0].point, [-0.225, -1.0], atol=3e-3)


def test_contact_with_a_turned_obstacle_is_at_its_corner() -> None:
    layout = Layout(np.array([[0.0, 0.0]]), np.array([np.pi / 4]))
    world = World(layout, start=Pose2(-1.0, 0.0, 0.0))
    world.advance(Command(0.3, 0.0, 0.0), 3.0)
    assert world.contacts
    corner = -0.225 * np.sqrt(2)
    np.testing.assert_allclose(world.contacts[0].point, [corner, 0.0], atol=3e-3)
    assert world.pose.x < corner - 0.225 + 5e-3  # never got past the corner


def test_goals_and_walls_are_solid_but_not_obstacles() -> None:
    world = World(EMPTY, start=Pose2(2.0, 0.0, 0.0))
    world.advance(Command(0.5, 0.0, 0.0), 3.0)
    kinds = {(c.kind, c.obstacle) for c in world.contacts}
    assert kinds == {("goal", -1)}
    back_wall_x = 2.6 + 0.3 - 0.04
    assert world.pose.x + 0.225 <= back_wall_x + 3e-3
    world = World(EMPTY, params=WorldParams(goals=False), start=Pose2(2.0, 0.0, 0.0))
    world.advance(Command(0.5, 0.0, 0.0), 3.0)
    assert {c.kind for c in world.contacts} == {"wall"}
    assert world.pose.x + 0.225 <= 3.0 + 0.01 + 3e-3


def test_no_contact_in_free_space() -> None:
    layout = generate_layout(3)
    world = World(layout, start=Pose2(-2.1, 0.0, 0.0))
    world.advance(Command(0.0, 0.0, 1.0), 2.0)  # turn on the spot at the start (kept clear)
    world.advance(Command(0.0, 0.0, 0.0), 1.0)
    assert world.contacts == ()
    assert not world.in_contact


@pytest.mark.parametrize("command", [Command(0.4, 0.0, 0.0), Command(-0.1, 0.3, 0.0), Command(0.0, 0.0, 1.5),
                                     Command(0.2, 0.2, 1.0)])
def test_step_response_is_first_order(command: Command) -> None:
    """With no acceleration limit each body velocity component is V (1 - exp(-t / tau))."""
    tau = 0.08
    robot = RobotParams(motor_tau=tau, max_accel=1e4, max_alpha=1e4, floor_friction=50.0)
    world = World(EMPTY, robot, start=Pose2(-1.0, 0.0, 0.0))
    t, v = [], []
    for _ in range(100):
        world.step(command)
        t.append(world.time)
        v.append(world.velocity_robot)
    closed = command.as_array()[None, :] * (1 - np.exp(-np.asarray(t) / tau))[:, None]
    np.testing.assert_allclose(v, closed, atol=1e-6)


def test_acceleration_limit_through_the_lag_follows_the_ramp_response() -> None:
    """A ramp a t (acceleration limit) through a first-order lag gives
    a (t - tau (1 - exp(-t / tau))) while the ramp lasts."""
    tau, a = 0.05, 1.0
    robot = RobotParams(motor_tau=tau, max_accel=a)
    world = World(EMPTY, robot, start=Pose2(-1.0, 0.0, 0.0))
    t, speed = [], []
    for _ in range(int(0.4 / DT)):  # ramp to 0.5 m/s lasts 0.5 s
        world.step(Command(0.3, 0.4, 0.0))
        t.append(world.time)
        speed.append(np.hypot(*world.velocity_robot[:2]))
    t = np.asarray(t)
    closed = a * (t - tau * (1 - np.exp(-t / tau)))
    np.testing.assert_allclose(speed, closed, atol=a * DT)  # the staircase ramp is within one step
    # and the direction is the commanded one all along
    v = world.velocity_robot
    assert np.arctan2(v[1], v[0]) == pytest.approx(np.arctan2(0.4, 0.3), abs=1e-6)


def test_acceleration_limits_hold_for_any_command_sequence() -> None:
    robot = RobotParams(motor_tau=0.0, max_accel=0.8, max_alpha=3.0)
    world = World(EMPTY, robot, start=Pose2(0.0, 0.0, 0.0))
    rng = np.random.default_rng(7)
    prev = world.setpoint
    for k in range(400):
        if k % 25 == 0:
            cmd = Command(*rng.uniform([-1, -1, -4], [1, 1, 4]))
        world.step(cmd)
        sp = world.setpoint
        assert np.hypot(*(sp[:2] - prev[:2])) <= 0.8 * DT + 1e-12
        assert abs(sp[2] - prev[2]) <= 3.0 * DT + 1e-12
        prev = sp


def test_commands_beyond_limits_or_nan_never_reach_the_motors() -> None:
    robot = RobotParams(max_speed=0.6, max_omega=1.5, motor_tau=0.0, max_accel=100.0, max_alpha=100.0)
    world = World(EMPTY, robot, start=Pose2(0.0, 0.0, 0.0))
    # |w_i| = |d_i . v + R omega| / r <= (|v| + R |omega|) / r for unit rolling directions d_i
    limit_wheels = (0.6 + robot.base.base_radius * 1.5) / robot.base.wheel_radius
    for _ in range(100):
        world.step(Command(30.0, 40.0, 9.0))
        assert np.hypot(*world.command.as_array()[:2]) <= 0.6 + 1e-12
        assert abs(world.command.omega) <= 1.5 + 1e-12
        assert np.all(np.isfinite(world.motor_speeds))
    v = world.velocity_robot
    assert np.hypot(v[0], v[1]) == pytest.approx(0.6, rel=1e-6)
    assert v[2] == pytest.approx(1.5, rel=1e-6)
    assert np.abs(world.motor_speeds).max() <= limit_wheels + 1e-9
    np.testing.assert_allclose(world.motor_speeds, body_to_wheels(robot.base, v), rtol=1e-9)
    world.step(np.array([np.nan, 0.1, 0.0]))
    assert world.refused_commands == 1
    assert world.command.as_array().tolist() == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="command"):
        world.step(np.zeros(2))


def _trajectory(seed: int) -> np.ndarray:
    robot = RobotParams(wheel_noise=0.05, slip=0.05, slip_noise=0.05)
    world = World(generate_layout(11), robot, seed=seed)
    out = []
    for k in range(300):
        world.step(Command(0.4 * np.cos(0.01 * k), 0.3 * np.sin(0.02 * k), 0.5))
        p = world.pose
        out.append((p.x, p.y, p.theta))
    return np.asarray(out)


def test_deterministic_in_process_and_across_processes() -> None:
    a, b = _trajectory(5), _trajectory(5)
    assert a.tobytes() == b.tobytes()
    assert not np.array_equal(a, _trajectory(6))
    code = (
        "import sys; sys.path.insert(0, 'tests'); import test_world as t; "
        "sys.stdout.write(t._trajectory(5).tobytes().hex())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=str(__import__("pathlib").Path(__file__).resolve().parent.parent))
    assert out.stdout == a.tobytes().hex()


@pytest.mark.parametrize("theta", [0.0, np.pi / 4])
def test_boundary_crossing_is_detected_when_a_corner_passes_the_line(theta: float) -> None:
    world = World(EMPTY, start=Pose2(0.0, 1.0, theta))
    corners_y = []
    # drive left in the world frame (robot frame velocity turned by -theta)
    v = np.array([np.sin(theta), np.cos(theta)]) * 0.3
    while not world.crossed_boundary and world.time < 3.0:
        world.step(Command(v[0], v[1], 0.0))
        p = world.pose
        corners_y.append(box_corners(p.xy, np.array([0.45, 0.45]), p.theta)[0, :, 1].max())
    assert world.crossed_boundary
    first = int(np.argmax(np.asarray(corners_y) > 1.5))
    assert corners_y[first] > 1.5 and (first == 0 or corners_y[first - 1] <= 1.5)
    assert world.crossings[0].time == pytest.approx((first + 1) * DT)
    assert world.crossings[0].side == 1


def test_driving_along_the_line_does_not_cross() -> None:
    world = World(EMPTY, start=Pose2(-2.0, -1.2, 0.0))  # edge at -1.425, line at -1.5
    world.advance(Command(0.5, 0.0, 0.0), 4.0)
    assert not world.crossed_boundary
    assert world.pose.x > -0.5
    world.advance(Command(0.0, -0.3, 0.0), 1.5)
    assert world.crossed_boundary and world.crossings[0].side == -1


def test_scan_agrees_with_pymunks_own_ray_queries() -> None:
    layout = generate_layout(4)
    world = World(layout, params=WorldParams(goals=False, walls=False))
    world.advance(Command(0.25, 0.05, 0.3), 1.5)
    scan = world.scan(120, max_range=4.0)
    pose = world.pose
    filt = pymunk.ShapeFilter()
    expected = []
    for a in line_angles(120) + pose.theta:
        end = (pose.x + 4.0 * np.cos(a), pose.y + 4.0 * np.sin(a))
        hits = [h for h in world.space.segment_query((pose.x, pose.y), end, 0.0, filt)
                if h.shape.collision_type == CT_OBSTACLE]
        expected.append(min((h.alpha * 4.0 for h in hits), default=np.inf))
    np.testing.assert_allclose(scan.ranges, expected, atol=1e-6)
    assert scan.time == pytest.approx(world.time)


def test_pose_history_and_time() -> None:
    world = World(EMPTY, start=Pose2(0.0, 0.0, 0.0))
    assert world.advance(Command(0.3, 0.0, 0.0), 0.5) == 100
    assert world.time == pytest.approx(0.5)
    then = world.pose
    world.advance(Command(0.3, 0.0, 0.0), 0.2)
    assert world.pose_at(0.5) == then


def test_bad_setup_is_refused() -> None:
    with pytest.raises(ValueError, match="overlaps"):
        World(ONE_BOX, start=Pose2(0.3, 0.0, 0.0))
    with pytest.raises(ParamsError, match="dt"):
        WorldParams(dt=0.5)
    with pytest.raises(ParamsError, match="slip"):
        RobotParams(slip=1.5)
    with pytest.raises(TypeError, match="Layout"):
        World("not a layout")  # type: ignore[arg-type]


finite_or_not = st.one_of(st.floats(-1e6, 1e6), st.sampled_from([np.nan, np.inf, -np.inf]))


@settings(max_examples=40)
@given(st.lists(st.tuples(finite_or_not, finite_or_not, finite_or_not), min_size=1, max_size=6))
def test_motors_only_ever_see_finite_limited_commands(commands) -> None:
    robot = RobotParams(max_speed=0.5, max_omega=2.0)
    world = World(EMPTY, robot, start=Pose2(0.0, 0.0, 0.0))
    bound = (0.5 + robot.base.base_radius * 2.0) / robot.base.wheel_radius
    for c in commands:
        for _ in range(5):
            world.step(np.array(c, dtype=float))
            cmd = world.command.as_array()
            assert np.all(np.isfinite(cmd))
            assert np.hypot(cmd[0], cmd[1]) <= 0.5 + 1e-9 and abs(cmd[2]) <= 2.0 + 1e-9
            assert np.all(np.isfinite(world.motor_speeds))
            assert np.abs(world.motor_speeds).max() <= bound + 1e-9
    assert world.refused_commands == 5 * sum(not np.all(np.isfinite(c)) for c in commands)


def test_without_noise_the_seed_does_not_matter() -> None:
    def run(seed: int) -> tuple[float, float, float]:
        world = World(EMPTY, start=Pose2(0.0, 0.0, 0.0), seed=seed)
        world.advance(Command(0.3, 0.2, 0.5), 1.0)
        p = world.pose
        return (p.x, p.y, p.theta)

    assert run(1) == run(2)
