"""SPA = IDWA, then the APF protection of Eqs. 6-8 (checked against apf_protect by hand)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from omnilab.planning.apf import APFParams
from omnilab.planning.base import VelocityLimits
from omnilab.planning.idwa import IDWA, IDWAParams
from omnilab.planning.spa import SPA, SPAParams
from omnilab.scan import Scan

N = 120
LIMITS = VelocityLimits()


def test_nothing_within_d_s_spa_is_idwa() -> None:
    r = np.full(N, np.inf)
    r[[2, 3, 4, 5]] = 1.5  # an obstacle far outside d_s = 0.6 m
    scan = Scan.from_ranges(r)
    goal, v0 = np.array([3.0, 0.2]), np.array([0.1, 0.0, 0.0])
    p = SPAParams(apf=APFParams(alpha=1.0))
    spa = SPA(p, LIMITS).step(scan, goal, v0, 0.05)
    idwa = IDWA(p.idwa, LIMITS).step(scan, goal, v0, 0.05)
    # F = alpha v_new with alpha = 1 and no repulsion: the protection changes nothing
    assert np.allclose(spa.command.as_array(), idwa.command.as_array())
    assert spa.debug.apf.repulsors.distances.size == 0


def test_repulsion_of_eq7_by_hand() -> None:
    # The closest obstacle line: 0.4 m at +90 deg (left). Eq. 7: F_rep = beta |v| (d_ob - d_s)
    # (cos, sin)(90 deg) = 4 * 0.25 * (0.4 - 0.6) * (0, 1) = (0, -0.2) m/s, pushing right.
    r = np.full(N, np.inf)
    r[30] = 0.4
    scan = Scan.from_ranges(r)
    apf = APFParams(alpha=1.0, beta_omni=4.0, speed=0.25, safe_distance=0.6, boundary_gain=0.0)
    p = SPAParams(idwa=IDWAParams(), apf=apf, accel_window=False)
    res = SPA(p, LIMITS).step(scan, np.array([3.0, 0.0]), np.zeros(3), 0.05)
    v_new = res.debug.v_new
    assert np.allclose(res.debug.v_protected, v_new + np.array([0.0, -0.2]))
    assert res.command.vy < v_new[1]  # turned away from the obstacle


def test_command_respects_the_velocity_window() -> None:
    r = np.full(N, np.inf)
    r[[0, 1, 2]] = 0.5
    res = SPA(SPAParams(), LIMITS).step(Scan.from_ranges(r), np.array([3.0, 0.0]), np.array([0.25, 0.0, 0.0]), 0.05)
    c = res.command.as_array()
    assert math.hypot(c[0] - 0.25, c[1]) <= LIMITS.max_accel * 0.05 + 1e-9


def test_reset_forgets_the_previous_gap() -> None:
    spa = SPA()
    spa.step(Scan.from_ranges(np.full(N, np.inf)), np.array([2.0, 0.0]), np.zeros(3), 0.05)
    assert spa.idwa._previous != (None, None)
    spa.reset()
    assert spa.idwa._previous == (None, None)


ranges_st = st.lists(st.one_of(st.floats(0.05, 4.0), st.just(math.inf)), min_size=N, max_size=N)


@settings(max_examples=40)
@given(ranges=ranges_st, boundary=ranges_st, goal=st.tuples(st.floats(-4, 4), st.floats(-4, 4)),
       vel=st.tuples(st.floats(-0.17, 0.17), st.floats(-0.17, 0.17)), dt=st.floats(0.01, 0.2),
       form=st.sampled_from(["paper", "team"]))
def test_spa_command_finite_and_within_limits(ranges, boundary, goal, vel, dt, form) -> None:
    p = SPAParams(apf=APFParams(form=form))
    v0 = np.array([vel[0], vel[1], 0.0])
    res = SPA(p, LIMITS).step(Scan.from_ranges(np.array(ranges), np.array(boundary)), np.array(goal), v0, dt)
    c = res.command.as_array()
    assert np.all(np.isfinite(c))
    assert math.hypot(c[0], c[1]) <= LIMITS.max_speed + 1e-9
    assert abs(c[2]) <= LIMITS.max_omega
    assert math.hypot(c[0] - v0[0], c[1] - v0[1]) <= LIMITS.max_accel * dt + 1e-9


def test_spa_needs_finite_goal() -> None:
    with pytest.raises(ValueError, match="finite"):
        SPA().step(Scan.from_ranges(np.full(N, np.inf)), np.array([np.inf, 0.0]), np.zeros(3), 0.05)


def test_viz_logs_windows_areas_headings_and_forces(tmp_path) -> None:
    from omnilab import viz
    from omnilab.camera.model import load_calibration
    from omnilab.viz.idwa import log_spa, sector_outline

    # the sector outline: the robot at both ends, the arc at the window's distance
    o = sector_outline(0.0, math.pi / 3, 2.5, n=5)
    assert np.allclose(o[0], 0) and np.allclose(o[-1], 0)
    assert np.allclose(np.hypot(o[1:-1, 0], o[1:-1, 1]), 2.5)
    assert np.allclose(np.degrees(np.arctan2(o[1:-1, 1], o[1:-1, 0])), [-60, -30, 0, 30, 60])
    r = np.full(N, np.inf)
    r[[0, 1, 2]] = 1.2
    r[[30, 31]] = 0.4
    scan = Scan.from_ranges(r)
    res = SPA().step(scan, np.array([3.0, 0.0]), np.zeros(3), 0.05)
    path = tmp_path / "spa.rrd"
    rec = viz.new_recording("test_spa", path)
    viz.set_frame(rec, 0, 0.0)
    log_spa(rec, res.debug, cal=load_calibration(), safe_distance=0.6)
    del rec
    entities = viz.recorded_entities(path)
    for e in ("/robot/idwa/window1", "/robot/idwa/window2", "/robot/idwa/areas_I", "/robot/idwa/areas_II",
              "/robot/idwa/chords_I", "/robot/idwa/theta_V", "/robot/idwa/theta_Vnew", "/robot/idwa/command",
              "/camera/idwa/window1", "/plots/idwa/theta_Vnew", "/robot/apf/force", "/plots/spa/apf_turn_deg",
              "/robot/idwa/window_names"):
        assert e in entities, e


def test_window_names_sit_on_the_edge_away_from_theta_v() -> None:
    from types import SimpleNamespace

    from omnilab.viz.idwa import _far_edge

    # A sector of +-60 deg around 0: theta_V at +20 deg is nearer the +60 edge, so the name goes
    # to -60; at -20 deg to +60; across the +-pi seam (centre 170 deg, theta_V -170 deg = 190 deg,
    # nearer the 230 deg edge) to 110 deg.
    w = SimpleNamespace(center=0.0, half_sector=math.radians(60))
    assert math.degrees(_far_edge(w, math.radians(20))) == pytest.approx(-60)
    assert math.degrees(_far_edge(w, math.radians(-20))) == pytest.approx(60)
    seam = SimpleNamespace(center=math.radians(170), half_sector=math.radians(60))
    assert math.degrees(_far_edge(seam, math.radians(-170))) == pytest.approx(110)


def test_repulsion_at_the_decided_speed_by_hand() -> None:
    # The closest obstacle line 0.4 m at +90 deg (left); the APF's configured |v| 1 m/s, the
    # IDWA deciding 0.5 m/s. Eq. 7 with the configured |v|: beta |v| (d_ob - d_s) =
    # 1 * 1 * (0.4 - 0.6) = -0.2 m/s (pushing right); with the decided |v|: 1 * 0.5 * (-0.2) = -0.1.
    r = np.full(N, np.inf)
    r[30] = 0.4
    scan = Scan.from_ranges(r)
    fast = VelocityLimits(max_speed=1.0)
    apf = APFParams(alpha=1.0, beta_omni=1.0, speed=1.0, safe_distance=0.6, boundary_gain=0.0)
    base = SPAParams(idwa=IDWAParams(speed=0.5), apf=apf, accel_window=False)
    for rule, push in (("configured", -0.2), ("decided", -0.1)):
        res = SPA(base.replace(repulsion_speed=rule), fast).step(scan, np.array([3.0, 0.0]), np.zeros(3), 0.05)
        assert res.debug.inner.speed == pytest.approx(0.5)
        rep = res.debug.v_protected - res.debug.v_new
        assert rep == pytest.approx([0.0, push], abs=1e-12)


def test_face_guard_keeps_the_side_face_off_a_box_in_the_simulator() -> None:
    """Tuning layout 1064 at 0.75 m/s (base at 2.5 m/s^2, the real physics engine): window II's
    area has crossed edges and its middle heading drives the front face into the box ahead
    (contact); with the face guard of spa.yaml the body slides along the box and arrives."""
    from omnilab.runfile import RunConfig
    from omnilab.sim.trial import run_trial

    cfg = RunConfig(method="spa").with_seed(1064).updated(("speed", 0.75), ("limits.max_accel", 2.5))
    assert cfg.planner.idwa.face_guard.time == 0.1  # spa.yaml's
    guarded = run_trial(cfg)
    unguarded = run_trial(cfg.updated(("idwa.face_guard.time", 0.0)))
    assert unguarded.outcome == "contact" and unguarded.contacts[0].kind == "obstacle"
    assert guarded.outcome == "success" and not guarded.contacts


def test_window_origin_by_hand() -> None:
    from omnilab.recording.decision import limits_met

    # The IDWA stops (the goal within its tolerance: speed 0, nothing near: no repulsion), so the
    # command is the window's origin less max_accel dt = 1.0 * 0.05 = 0.05 m/s towards 0.
    # Step 1, measured 0.5 m/s and no command yet: both origins start from 0.5 -> 0.45.
    # Step 2, measured 0.48 m/s (the base trails): "measured" -> 0.48 - 0.05 = 0.43;
    # "commanded" -> the last command 0.45 - 0.05 = 0.40.
    scan, goal = Scan.from_ranges(np.full(N, np.inf)), np.array([0.01, 0.0])
    for origin, second in (("measured", 0.43), ("commanded", 0.40)):
        spa = SPA(SPAParams(window_origin=origin), VelocityLimits(max_speed=1.0))
        first = spa.step(scan, goal, np.array([0.5, 0.0, 0.0]), 0.05).command
        assert (first.vx, first.vy) == pytest.approx((0.45, 0.0), abs=1e-12)
        res = spa.step(scan, goal, np.array([0.48, 0.0, 0.0]), 0.05)
        cmd = res.command
        assert (cmd.vx, cmd.vy) == pytest.approx((second, 0.0), abs=1e-12)
        # The decision record's "accel_window" label measures from the window's own origin: the
        # command sits max_accel dt = 0.05 from it in both cases (from the measured 0.48, 0.40 is 0.08).
        met = limits_met([cmd.vx, cmd.vy, cmd.omega], res.debug, VelocityLimits(max_speed=1.0), 0.05,
                         np.array([0.48, 0.0, 0.0]))
        assert "accel_window" in met
        spa.reset()  # forgets the last command: the next window starts from the measured velocity
        again = spa.step(scan, goal, np.array([0.48, 0.0, 0.0]), 0.05).command
        assert again.vx == pytest.approx(0.43, abs=1e-12)


def test_window_origin_is_checked() -> None:
    from omnilab.params import ParamsError

    with pytest.raises(ParamsError, match="window_origin"):
        SPAParams(window_origin="setpoint")


@pytest.mark.parametrize("origin", ["measured", "commanded"])
def test_braking_distance_of_the_window_origin_in_the_simulator(origin: str) -> None:
    """The simulated base (2.5 m/s^2 set-point ramp, motors' lag tau 0.05 s) braking from 1 m/s to
    rest, a command every 0.05 s from the velocity window: around the last command it brakes at
    its max_accel, closed form v^2 / (2 a) + v tau = 0.2 + 0.05 = 0.25 m; around the measured
    velocity the window's origin trails the set point and the deceleration is about
    a dt / (dt + tau) (half) to two thirds of a: 0.35-0.45 m."""
    from omnilab.geometry import Pose2
    from omnilab.planning.base import Command
    from omnilab.planning.idwa import velocity_window
    from omnilab.planning.spa import window_origin
    from omnilab.sim.field import Layout
    from omnilab.sim.world import RobotParams, World

    a, v, dt = 2.5, 1.0, 0.05
    robot = RobotParams(max_accel=a, max_speed=v)
    world = World(Layout(np.zeros((0, 2)), np.zeros(0)), robot, start=Pose2(-2.0, 0.0, 0.0))
    sent = Command(v, 0.0, 0.0)
    world.advance(sent, 1.0)  # at 1 m/s
    x0 = world.pose.x
    for _ in range(40):  # 2 s
        o = window_origin(np.asarray(world.velocity_robot, dtype=float), sent, origin)
        vx, vy = velocity_window(np.zeros(2), o[:2], a, dt)
        sent = Command(float(vx), float(vy), 0.0)
        world.advance(sent, dt)
    assert float(np.hypot(*world.velocity_robot[:2])) < 1e-3
    distance = world.pose.x - x0
    if origin == "commanded":
        assert distance == pytest.approx(v * v / (2 * a) + v * robot.motor_tau, abs=0.005)
    else:
        assert 0.35 <= distance <= v * v / (2 * a * dt / (dt + robot.motor_tau)) + v * robot.motor_tau
