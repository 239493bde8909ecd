"""The APF against the closed forms of Eqs. 5.1-5.3 and 6-8, and the paper's Fig. 11 situations."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from omnilab.geometry import Pose2
from omnilab.params import ParamsError
from omnilab.planning.apf import APF, APFParams, apf_protect, khatib_forces
from omnilab.planning.base import VelocityLimits
from omnilab.scan import Scan, line_angles
from omnilab.sim.field import Layout, exact_ranges
from omnilab.viz.planning_figures import field_forces

N = 120
ANGLES = line_angles(N)


def one_line_scan(index, distance, boundary=None):
    """Nothing seen except line ``index`` at ``distance`` (and optionally a boundary line)."""
    r = np.full(N, np.inf)
    r[index] = distance
    b = np.full(N, np.inf)
    if boundary is not None:
        b[boundary[0]] = boundary[1]
    return Scan.from_ranges(r, b)


def box_scan(centres, pose):
    layout = Layout(np.array(centres, dtype=float), np.zeros(len(centres)))
    ranges, boundary = exact_ranges(layout, pose, ANGLES)
    return Scan.from_ranges(ranges, boundary)


# ---- Eqs. 5.1-5.3 (Khatib, APF class) -------------------------------------------------------------

@given(st.integers(0, N - 1), st.floats(0.05, 1.2), st.floats(0.5, 3.0), st.floats(-math.pi, math.pi),
       st.floats(0.1, 3.0), st.floats(1.0, 40.0), st.floats(0.3, 1.0))
def test_khatib_closed_form(index, d_ob, goal_dist, goal_angle, alpha, beta, d_s):
    params = APFParams(alpha=alpha, beta=beta, safe_distance=d_s)
    goal = goal_dist * np.array([math.cos(goal_angle), math.sin(goal_angle)])
    dbg = khatib_forces(goal, one_line_scan(index, d_ob), params)
    att = alpha * 0.25 * goal / goal_dist  # alpha v, |v| = 0.25 m/s (beyond arrive_radius 0.3 m)
    theta = ANGLES[index]
    rep = (-beta * (d_s - d_ob) ** 2 * 0.25 * np.array([math.cos(theta), math.sin(theta)])
           if d_ob <= d_s else np.zeros(2))
    np.testing.assert_allclose(dbg.attraction, att, atol=1e-12)
    np.testing.assert_allclose(dbg.repulsion, rep, atol=1e-12)
    np.testing.assert_allclose(dbg.force, att + rep, atol=1e-12)


def test_repulsion_starts_at_safe_distance_not_robot_radius():
    p = APFParams()
    just_inside = khatib_forces(np.array([3.0, 0.0]), one_line_scan(0, p.safe_distance - 0.01), p)
    just_outside = khatib_forces(np.array([3.0, 0.0]), one_line_scan(0, p.safe_distance + 0.01), p)
    assert just_inside.repulsion[0] < 0 and np.all(just_outside.repulsion == 0)
    assert just_inside.repulsion[0] == pytest.approx(-p.beta * 0.01**2 * p.speed)


def test_boundary_lines_repel():
    p = APFParams()
    left = N // 4  # 90 degrees
    dbg = khatib_forces(np.array([3.0, 0.0]), one_line_scan(0, math.inf, boundary=(left, 0.4)), p)
    assert dbg.repulsion[1] == pytest.approx(-p.beta * 0.2**2 * p.speed)
    off = khatib_forces(np.array([3.0, 0.0]), one_line_scan(0, math.inf, boundary=(left, 0.4)),
                        p.replace(boundary_gain=0.0))
    assert np.all(off.repulsion == 0)


def test_closest_vs_all():
    r = np.full(N, np.inf)
    r[[0, 1, 119]] = [0.4, 0.5, 0.5]
    scan = Scan.from_ranges(r)
    closest = khatib_forces(np.array([3.0, 0.0]), scan, APFParams())
    every = khatib_forces(np.array([3.0, 0.0]), scan, APFParams(repulsion="all"))
    assert closest.forces.shape == (1, 2) and every.forces.shape == (3, 2)
    p = APFParams()
    expected = -p.beta * p.speed * (0.2**2 + 2 * 0.1**2 * math.cos(ANGLES[1]))
    assert every.repulsion[0] == pytest.approx(expected)


# ---- Eqs. 6-8 (apf_protect) -----------------------------------------------------------------------

@given(st.integers(0, N - 1), st.floats(0.05, 0.59), st.floats(-0.25, 0.25), st.floats(-0.25, 0.25))
def test_protect_paper_closed_form(index, d_ob, vx, vy):
    p = APFParams()
    v, dbg = apf_protect(np.array([vx, vy]), one_line_scan(index, d_ob), p)
    theta = ANGLES[index]
    rep = p.beta_omni * p.speed * (d_ob - p.safe_distance) * np.array([math.cos(theta), math.sin(theta)])
    np.testing.assert_allclose(v, p.alpha * np.array([vx, vy]) + rep, atol=1e-12)
    assert dbg.form == "paper"
    # repulsion points away from the obstacle
    assert rep @ np.array([math.cos(theta), math.sin(theta)]) < 0


def test_protect_team_variant_by_hand():
    """Team: F = d_s u_heading - sum (d_s - d_i) u_i over lines within d_s; speed of v_new kept."""
    r = np.full(N, np.inf)
    r[[10, 11]] = [0.5, 0.4]  # 30 and 33 degrees to the left
    scan = Scan.from_ranges(r)
    p = APFParams(form="team")
    v, dbg = apf_protect(np.array([0.2, 0.0]), scan, p)
    f = np.array([0.6, 0.0])
    for i, d in ((10, 0.5), (11, 0.4)):
        f -= (0.6 - d) * np.array([math.cos(ANGLES[i]), math.sin(ANGLES[i])])
    np.testing.assert_allclose(dbg.force, f, atol=1e-12)
    np.testing.assert_allclose(v, 0.2 * f / np.linalg.norm(f), atol=1e-12)


def test_protect_leaves_free_space_alone():
    v, dbg = apf_protect(np.array([0.2, -0.1]), one_line_scan(5, 2.0), APFParams())
    np.testing.assert_allclose(v, [0.2, -0.1])
    assert not dbg.local_minimum and dbg.clearance == math.inf


def test_protect_bad_input():
    with pytest.raises(ValueError, match="v_new_robot"):
        apf_protect(np.array([np.nan, 0.0]), one_line_scan(0, 1.0), APFParams())
    with pytest.raises(ParamsError, match="safe_distance"):
        APFParams(safe_distance=0.0)
    with pytest.raises(ParamsError, match="form"):
        APFParams(form="other")


# ---- Fig. 11: local minimum and oscillation ------------------------------------------------------

def test_local_minimum_obstacle_between_robot_and_goal():
    """Fig. 11(b): an obstacle face straight between robot and goal at the equilibrium distance
    d_s - sqrt(alpha / beta) = 0.35 m: F vanishes, the robot stalls, the debug says so."""
    p = APFParams()
    d_eq = p.safe_distance - math.sqrt(p.alpha / p.beta)
    dbg = khatib_forces(np.array([2.0, 0.0]), one_line_scan(0, d_eq), p)
    assert np.linalg.norm(dbg.force) < 1e-12 and dbg.local_minimum
    planner = APF(p)
    for _ in range(p.stall_steps):
        res = planner.step(one_line_scan(0, d_eq), np.array([2.0, 0.0]), np.zeros(3), 0.1)
    assert res.debug.stalled and res.command.speed < 1e-9


def test_local_minimum_closed_loop():
    """Closed loop (exact motion, exact scans of a box in front of the goal): the APF robot
    creeps to a stop in front of the box, short of the goal, and reports a stall."""
    planner, pose, dt = APF(), Pose2(0.0, 0.0, 0.0), 0.1
    goal = np.array([2.5, 0.0])
    for _ in range(300):
        scan = box_scan([(1.2, 0.0)], pose)
        res = planner.step(scan, goal - pose.xy, np.zeros(3), dt)
        pose = Pose2(pose.x + res.command.vx * dt, pose.y + res.command.vy * dt, 0.0)
    assert res.debug.stalled and res.debug.local_minimum
    assert pose.x < 1.2 - 0.225 and abs(pose.y) < 1e-6


def test_oscillation_between_two_obstacles():
    """Fig. 11(a): two obstacles with a gap; the closest one alternates from side to side, the
    force turns left, right, left ... and the monitor flags oscillation."""
    p = APFParams()
    planner = APF(p)
    left, right = N // 12, N - N // 12  # +-30 degrees
    flags = []
    for k in range(12):
        r = np.full(N, np.inf)
        r[left], r[right] = (0.40, 0.45) if k % 2 == 0 else (0.45, 0.40)
        res = planner.step(Scan.from_ranges(r), np.array([2.0, 0.0]), np.zeros(3), 0.1)
        flags.append(res.debug.oscillating)
        assert math.copysign(1, res.debug.turn) == (-1 if k % 2 == 0 else 1)
    assert not flags[0] and flags[-1]
    planner.reset()
    r = np.full(N, np.inf)
    r[left] = 0.4
    for _ in range(12):
        res = planner.step(Scan.from_ranges(r), np.array([2.0, 0.0]), np.zeros(3), 0.1)
    assert not res.debug.oscillating


def test_oscillation_closed_loop_in_a_gap():
    """Closed loop between two boxes whose gap is narrower than the safe zone: the closest-obstacle
    repulsion pushes the robot from one side to the other; the monitor sees the flips."""
    planner, pose, dt = APF(), Pose2(0.0, 0.02, 0.0), 0.1
    goal = np.array([3.0, 0.0])
    seen = False
    for _ in range(150):
        scan = box_scan([(1.0, 0.55), (1.0, -0.55)], pose)
        res = planner.step(scan, goal - pose.xy, np.zeros(3), dt)
        pose = Pose2(pose.x + res.command.vx * dt, pose.y + res.command.vy * dt, 0.0)
        seen |= res.debug.oscillating
    assert seen


def test_apf_commands_within_limits():
    limits = VelocityLimits(max_speed=0.2)
    planner = APF(APFParams(beta=200.0), limits)
    res = planner.step(one_line_scan(0, 0.1), np.array([2.0, 0.0]), np.zeros(3), 0.1)
    assert res.command.speed <= 0.2 + 1e-12 and res.command.omega == 0.0


def test_field_forces_point_away_from_obstacle_and_to_goal():
    layout = Layout(np.array([[0.0, 0.0]]), np.zeros(1))
    xs, ys = np.array([-0.5, -1.5]), np.array([0.0])
    forces, _ = field_forces(layout, np.array([2.0, 0.0]), APFParams(), xs, ys)
    assert forces[0, 1, 0] > 0  # far from the box: attraction towards the goal (+x)
    assert forces[0, 0, 0] < 0  # 0.275 m from the face: repulsion wins, pushed back
    inside, _ = field_forces(layout, np.array([2.0, 0.0]), APFParams(), np.array([0.0]), np.array([0.0]))
    assert np.isnan(inside).all()


def test_viz_logs_apf_forces(tmp_path):
    from omnilab import viz
    from omnilab.viz.planning import log_apf, log_plan_result

    scan = box_scan([(0.6, 0.1)], Pose2())
    res = APF().step(scan, np.array([2.0, 0.0]), np.zeros(3), 0.1)
    path = tmp_path / "apf.rrd"
    rec = viz.new_recording("test_apf", path)
    viz.set_frame(rec, 0, 0.0)
    log_plan_result(rec, res, root="robot_apf")
    log_apf(rec, res.debug, safe_distance=0.6)
    viz.close(rec)
    entities = viz.recorded_entities(path)
    for e in ("/robot_apf/apf/attraction", "/robot_apf/apf/repulsion", "/robot_apf/apf/force",
              "/plots_apf/apf/force", "/plots_apf/apf/local_minimum", "/robot/apf/safe_distance"):
        assert e in entities, (e, sorted(entities))


@given(st.lists(st.one_of(st.just(math.inf), st.floats(0.0, 4.0)), min_size=24, max_size=24),
       st.lists(st.one_of(st.just(math.inf), st.floats(0.0, 4.0)), min_size=24, max_size=24),
       st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.sampled_from(["paper", "team"]),
       st.sampled_from(["closest", "all"]))
def test_random_scans_give_finite_commands_within_limits(ranges, boundary, gx, gy, form, repulsion):
    scan = Scan.from_ranges(np.repeat(ranges, 5), np.repeat(boundary, 5))
    params = APFParams(form=form, repulsion=repulsion)
    limits = VelocityLimits()
    res = APF(params, limits).step(scan, np.array([gx, gy]), np.zeros(3), 0.1)
    assert np.isfinite(res.command.as_array()).all() and res.command.speed <= limits.max_speed + 1e-12
    v, dbg = apf_protect(np.array([gx, gy]) * 0.1, scan, params)
    assert np.isfinite(v).all() and np.isfinite(dbg.force).all()
    # every repulsion points away from its obstacle (or is zero at d_s)
    if dbg.forces.size:
        assert np.all(np.einsum("ij,ij->i", dbg.forces, dbg.repulsors.directions) <= 1e-12)


def test_planner_protocol():
    from omnilab.planning.base import Planner
    from omnilab.planning.dwa import DWA

    assert isinstance(APF(), Planner) and isinstance(DWA(), Planner)
    assert APF().name == "apf" and DWA().name == "dwa"
