"""IDWA against hand-worked cases from the paper's figures and properties that must always hold."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from omnilab.geometry import Pose2
from omnilab.params import ParamsError
from omnilab.planning.base import VelocityLimits
from omnilab.planning.idwa import (
    IDWA,
    IDWAParams,
    circular_runs,
    classify,
    deflection,
    free_areas,
    omni_velocity,
    velocity_window,
    window_geometry,
)
from omnilab.planning.idwa.areas import AREA, DEFLECTIONS
from omnilab.planning.idwa.params import Alignment, Braking, FaceGuard, SpeedDrops, Widening
from omnilab.planning.idwa.windows import area_records
from omnilab.scan import Scan, line_angles
from omnilab.sim.field import Layout, exact_ranges

N = 120
DEG = math.pi / 180
LIMITS = VelocityLimits()


def idx(deg: float) -> int:
    """Index of the scan line at ``deg`` degrees (3 degrees apart, 0 at the front)."""
    return int(round(deg / 3.0)) % N


def scan_with(lines: dict[float, float]) -> Scan:
    r = np.full(N, np.inf)
    for deg, dist in lines.items():
        r[idx(deg)] = dist
    return Scan.from_ranges(r)


def point(deg: float, dist: float) -> np.ndarray:
    return dist * np.array([math.cos(deg * DEG), math.sin(deg * DEG)])


# ------------------------------------------------------------------ Fig. 16, Eq. 9


def test_eq9_direction_and_speed_to_robot_frame() -> None:
    assert np.allclose(omni_velocity(0.0, 0.25), [0.25, 0.0])  # straight ahead: +x
    assert np.allclose(omni_velocity(math.pi / 2, 0.25), [0.0, 0.25])  # CCW positive: left is +y
    assert np.allclose(omni_velocity(-math.pi / 6, 0.2), [0.2 * math.sqrt(3) / 2, -0.1])


# ------------------------------------------------------------------ free areas (Fig. 17)


def test_runs_are_circular_and_short_runs_merge() -> None:
    m = np.zeros(12, dtype=bool)
    m[[0, 1, 11]] = True  # one blocked run across the wrap-around
    runs = circular_runs(m)
    assert sorted(zip(runs.start.tolist(), runs.length.tolist(), runs.blocked.tolist())) == [(2, 9, False),
                                                                                        (11, 3, True)]
    # a single blocked line (a strut) becomes free; a 2-line free run between obstacles blocked
    m = np.zeros(20, dtype=bool)
    m[5] = True
    m[10:13] = True
    m[15:20] = True  # free run 13-14 (2 lines) is too short
    merged, _ = classify(np.where(m, 0.5, np.inf), 1.0, min_free_run=4, min_blocked_run=2)
    expect = np.zeros(20, dtype=bool)
    expect[10:20] = True
    assert np.array_equal(merged, expect)


# ------------------------------------------------------------------ widths (Fig. 18, Eqs. 10-11)


def two_obstacles(left_start: float) -> dict[float, float]:
    """Obstacle R: lines at -9, -6, -3 deg, 1.2, 1.1, 1.0 m; obstacle L: three lines from
    ``left_start`` deg at 1.0, 1.05, 1.1 m."""
    lines = {-9.0: 1.2, -6.0: 1.1, -3.0: 1.0}
    lines.update({left_start: 1.0, left_start + 3: 1.05, left_start + 6: 1.1})
    return lines


def window_one_gaps(scan: Scan) -> list:
    """Window I's free areas (default parameters, target straight ahead) narrower than 60 lines."""
    p = IDWAParams()
    d = np.asarray(scan.ranges)
    a0, res = float(scan.angles[0]), scan.resolution
    _, runs = classify(d, p.far_distance, p.min_free_run, p.min_blocked_run)
    geometry = window_geometry(d, runs, p.far_distance, a0, res, p.clearance_radius, DEFLECTIONS.index(p.deflection),
                               p.chord_lines, 0)
    out = np.empty(runs.count, dtype=AREA)
    count = free_areas(out, 0, runs, geometry, a0, res, 0.0, p.far_half_sector, 0.0, p.heading_rule == "team",
                       p.required_width)
    return [a for a in area_records(out[:count]) if a.n_lines < 60]


def test_fig18_width_is_the_shortest_of_the_nine_chords() -> None:
    lines = two_obstacles(30.0)
    gap = window_one_gaps(scan_with(lines))
    assert len(gap) == 1 and gap[0].start == 0 and gap[0].n_lines == 10  # lines 0..27 deg
    # By hand: the 3 x 3 distances between the points of R (R_i) and L (L_j), law of cosines.
    by_hand = {}
    for ra, rd in ((-9.0, 1.2), (-6.0, 1.1), (-3.0, 1.0)):
        for la, ld in ((30.0, 1.0), (33.0, 1.05), (36.0, 1.1)):
            by_hand[(ra, la)] = math.sqrt(rd**2 + ld**2 - 2 * rd * ld * math.cos((la - ra) * DEG))
    # the shortest: R3 (-3 deg, 1.0 m) to L1 (30 deg, 1.0 m), an isosceles chord 2 sin(16.5 deg)
    assert min(by_hand, key=by_hand.get) == (-3.0, 30.0)
    assert min(by_hand.values()) == pytest.approx(2 * math.sin(16.5 * DEG))
    assert gap[0].width == pytest.approx(2 * math.sin(16.5 * DEG), abs=1e-9)
    # ... and the chord's end points are those two scan-line points
    assert np.allclose(gap[0].chord, [point(-3.0, 1.0), point(30.0, 1.0)])
    assert gap[0].wide_enough  # 0.568 m >= 0.45 m robot + 0.05 m margin


def test_gap_narrower_than_the_robot_is_refused() -> None:
    scan = scan_with(two_obstacles(24.0))  # chord 2 sin(13.5 deg) = 0.467 m < 0.5 m
    gap = window_one_gaps(scan)
    assert gap[0].width == pytest.approx(2 * math.sin(13.5 * DEG), abs=1e-9)
    assert not gap[0].wide_enough
    # The target straight ahead lies behind the narrow gap: IDWA must go round, not through.
    dbg = IDWA(IDWAParams(), LIMITS).plan(scan, np.array([3.0, 0.0]), np.zeros(3), 0.05)
    h = dbg.theta_Vnew / DEG
    assert not (-9.0 <= h <= 30.0), h


# ------------------------------------------------------------------ Eq. 14's two branches


def eq14_case(target_deg: float) -> tuple:
    """One obstacle at 15, 18, 21 deg, 0.7 m (within window II); r = 0.225 m, no clearance."""
    p = IDWAParams(clearance=0.0, deflection="atan")
    scan = scan_with({15.0: 0.7, 18.0: 0.7, 21.0: 0.7})
    dbg = IDWA(p, LIMITS).plan(scan, 3.0 * np.array([math.cos(target_deg * DEG), math.sin(target_deg * DEG)]),
                               np.zeros(3), 0.05)
    return p, dbg


def test_eq14_clear_branch_keeps_theta_v() -> None:
    p, dbg = eq14_case(-30.0)
    # theta_R = 45 deg to the nearest obstacle line (15 deg): r = 0.225 <= D_R tan(theta_R) = 0.7
    assert p.robot_half_width <= 0.7 * math.tan(45 * DEG)
    assert not dbg.deflected
    assert dbg.theta_Vnew == pytest.approx(-30.0 * DEG)
    assert dbg.theta_V == pytest.approx(-30.0 * DEG)


def test_eq14_deflect_branch() -> None:
    p, dbg = eq14_case(10.0)
    # theta_R = 5 deg: r = 0.225 > 0.7 tan(5 deg) = 0.061: deflect to X - atan(r / D_R), X = 15 deg
    assert p.robot_half_width > 0.7 * math.tan(5 * DEG)
    assert dbg.deflected
    assert dbg.theta_min == pytest.approx(15.0 * DEG)
    assert dbg.D_R == pytest.approx(0.7)
    assert dbg.theta_Vnew == pytest.approx(15.0 * DEG - math.atan(0.225 / 0.7))
    assert dbg.theta_Vnew / DEG == pytest.approx(-2.82, abs=0.01)


def test_team_asin_rule_clears_by_exactly_r() -> None:
    p = IDWAParams(clearance=0.0, deflection="asin")
    scan = scan_with({15.0: 0.7, 18.0: 0.7, 21.0: 0.7})
    dbg = IDWA(p, LIMITS).plan(scan, np.array([3.0, 0.5]), np.zeros(3), 0.05)
    # lateral distance of the 15-degree point from the path = d sin(angle) = r
    assert 0.7 * math.sin(15.0 * DEG - dbg.theta_Vnew) == pytest.approx(0.225)


# ------------------------------------------------------------------ two windows (Figs. 20-21)


def clears_box(heading: float, center: np.ndarray, half: float, r: float) -> bool:
    """Does the straight path from the origin along ``heading`` pass an axis-aligned box
    (centre, half side) with every corner on one side at lateral distance >= r?"""
    corners = center + half * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]])
    lateral = -math.sin(heading) * corners[:, 0] + math.cos(heading) * corners[:, 1]
    return bool(np.all(lateral >= r) or np.all(lateral <= -r))


def test_fig21_window_one_avoids_a_far_obstacle_early() -> None:
    box = np.array([2.0, 0.05])
    layout = Layout(box[None, :], np.zeros(1))
    r, b = exact_ranges(layout, Pose2(0.0, 0.0, 0.0), line_angles(N))  # ray-traced scan
    scan = Scan.from_ranges(r, b)
    goal = np.array([4.0, 0.0])
    both = IDWA(IDWAParams(), LIMITS).plan(scan, goal, np.zeros(3), 0.05)
    near_only = IDWA(IDWAParams(far_distance=0.85), LIMITS).plan(scan, goal, np.zeros(3), 0.05)
    # Window II alone sees nothing within 0.85 m and heads straight into the box ...
    assert near_only.theta_Vnew == pytest.approx(0.0)
    assert not clears_box(near_only.theta_Vnew, box, 0.225, 0.225)
    # ... window I already steers so that the straight path clears the box by the half-width.
    assert both.window1.chosen >= 0
    assert clears_box(both.theta_Vnew, box, 0.225, 0.225)


def test_window_one_widens_when_nothing_fits() -> None:
    # A wall of lines from -66 to +66 deg at 1.5 m: nothing within +-60 deg is free.
    lines = {float(a): 1.5 for a in range(-66, 67, 3)}
    dbg = IDWA(IDWAParams(), LIMITS).plan(scan_with(lines), np.array([3.0, 0.0]), np.zeros(3), 0.05)
    assert dbg.window1.widened
    assert dbg.window1.half_sector == pytest.approx(IDWAParams().far_wide_half_sector)
    assert abs(dbg.window1.heading) > 66 * DEG


# ------------------------------------------------------------------ hysteresis


def symmetric_two_gaps() -> np.ndarray:
    r = np.full(N, np.inf)
    for deg in range(-9, 10, 3):  # an obstacle straight ahead at 1.5 m
        r[idx(deg)] = 1.5
    for deg in list(range(36, 55, 3)) + list(range(-54, -35, 3)):  # and one on each side
        r[idx(deg)] = 1.5
    return r


def chosen_sides(hysteresis: float, frames: int = 60) -> list[int]:
    base = symmetric_two_gaps()
    rng = np.random.default_rng(7)
    planner = IDWA(IDWAParams(hysteresis=hysteresis), LIMITS)
    sides = []
    for _ in range(frames):
        noisy = np.where(np.isfinite(base), base + rng.normal(0.0, 0.03, N), np.inf)
        dbg = planner.plan(Scan.from_ranges(noisy), np.array([3.0, 0.0]), np.zeros(3), 0.05)
        sides.append(int(np.sign(dbg.window1.heading)))
    return sides


def test_gap_choice_is_stable_under_scan_noise() -> None:
    with_h = chosen_sides(IDWAParams().hysteresis)
    assert len(set(with_h)) == 1 and with_h[0] != 0
    # the control: without hysteresis the same noise makes the choice flip
    without = chosen_sides(0.0)
    assert len(set(without)) == 2


# ------------------------------------------------------------------ velocity window, params


def test_velocity_window_keeps_the_reachable_velocity() -> None:
    v = velocity_window(np.array([0.0, 0.25]), np.array([0.25, 0.0]), 1.0, 0.05)
    assert np.hypot(*(v - [0.25, 0.0])) == pytest.approx(0.05)
    assert np.allclose(velocity_window(np.array([0.2, 0.0]), np.array([0.19, 0.0]), 1.0, 0.05), [0.2, 0.0])


def test_bad_params_name_the_field() -> None:
    with pytest.raises(ParamsError, match="near_distance"):
        IDWAParams(near_distance=3.0)
    with pytest.raises(ParamsError, match="deflection"):
        IDWAParams(deflection="tan")  # type: ignore[arg-type]
    with pytest.raises(ParamsError, match="min_free_run"):
        IDWAParams(min_free_run=0)


def test_bad_input_is_refused() -> None:
    scan = scan_with({})
    with pytest.raises(ValueError, match="finite"):
        IDWA().plan(scan, np.array([np.nan, 0.0]), np.zeros(3), 0.05)
    with pytest.raises(ValueError, match="dt"):
        IDWA().plan(scan, np.array([1.0, 0.0]), np.zeros(3), 0.0)


# ------------------------------------------------------------------ properties

ranges_st = st.lists(st.one_of(st.floats(0.05, 4.0), st.just(math.inf)), min_size=N, max_size=N)


@settings(max_examples=40)
@given(ranges=ranges_st, boundary=ranges_st,
       goal=st.tuples(st.floats(-4, 4), st.floats(-4, 4)),
       vel=st.tuples(st.floats(-0.25, 0.25), st.floats(-0.25, 0.25)),
       dt=st.floats(0.01, 0.2), yaw_rate=st.floats(-2.0, 2.0),
       rule=st.sampled_from(["atan", "asin", "square"]), heading=st.sampled_from(["paper", "team"]),
       align=st.sampled_from([0.0, 4.0, 50.0]), face_guard=st.sampled_from([0.0, 0.1, 0.01]))
def test_command_is_finite_and_within_limits(ranges, boundary, goal, vel, dt, yaw_rate, rule, heading,
                                             align, face_guard) -> None:
    v0 = np.array([vel[0], vel[1], yaw_rate])
    if np.hypot(*v0[:2]) > LIMITS.max_speed:
        v0[:2] *= LIMITS.max_speed / np.hypot(*v0[:2])
    p = IDWAParams(deflection=rule, heading_rule=heading, alignment=Alignment(align), face_guard=FaceGuard(face_guard))
    res = IDWA(p, LIMITS).step(Scan.from_ranges(np.array(ranges), np.array(boundary)), np.array(goal), v0, dt)
    c = res.command.as_array()
    assert np.all(np.isfinite(c))
    assert math.hypot(c[0], c[1]) <= LIMITS.max_speed + 1e-9
    assert abs(c[2]) <= LIMITS.max_omega
    assert math.hypot(c[0] - v0[0], c[1] - v0[1]) <= LIMITS.max_accel * dt + 1e-9  # V_d
    if align == 0.0:
        assert c[2] == 0.0  # the paper's base translates without turning
    elif res.debug.speed > 0:
        assert abs(c[2] - yaw_rate) <= LIMITS.max_alpha * dt + 1e-9  # the angular window


@pytest.mark.parametrize(("heading_deg", "yaw_rate", "expected"), [
    (30.0, 0.0, 0.2),  # e = +30 deg: k e = 2.09 rad/s, but only max_alpha dt = 0.2 from rest
    (30.0, 1.95, 2.0),  # within the window of 1.95 +- 0.2, then the limit max_omega = 2
    (10.0, 0.5, 4 * 10 * DEG),  # k e = 0.698 rad/s, reachable from 0.5
    (60.0, 0.0, -0.2),  # e = 60 - 90 = -30 deg: the left face turns (clockwise) towards the heading
    (-80.0, -0.6, -0.6 + 0.2),  # e = -80 + 90 = +10 deg: k e = 0.698, the window allows -0.4
    (0.0, 0.3, 0.1),  # square already: brake the turn within the window
])
def test_alignment_turns_the_nearest_face_square_to_the_heading(heading_deg, yaw_rate, expected) -> None:
    # An empty scan, the goal far away at heading_deg: theta_Vnew = theta_V, so omega = k e with
    # e the heading's angle from the nearest of the body's four axes, within the windows.
    p = IDWAParams(alignment=Alignment(4.0))
    goal = 3.0 * np.array([math.cos(heading_deg * DEG), math.sin(heading_deg * DEG)])
    res = IDWA(p, LIMITS).step(Scan.from_ranges(np.full(N, np.inf)), goal, np.array([0.0, 0.0, yaw_rate]), 0.05)
    assert res.debug.theta_Vnew == pytest.approx(heading_deg * DEG)
    assert res.command.omega == pytest.approx(expected, abs=1e-9)


def test_aligned_body_meets_its_heading_face_on_in_the_simulator() -> None:
    # The real base (pymunk) on an empty field driving to a goal 22 deg off its front: with the
    # alignment the body turns until its front faces the way it moves; without, it never turns.
    from omnilab.sim.field import Layout
    from omnilab.sim.world import World

    start, goal = Pose2(-2.0, -0.6, 0.0), np.array([1.0, 0.6])
    bearing = math.atan2(goal[1] - start.y, goal[0] - start.x)  # 21.8 deg
    for gain, final_yaw in ((4.0, bearing), (0.0, 0.0)):
        world = World(Layout(np.zeros((0, 2)), np.zeros(0), seed=0), start=start, seed=0)
        idwa = IDWA(IDWAParams(alignment=Alignment(gain)), LIMITS)
        for _ in range(60):  # 3 s at 20 Hz
            pose = world.pose
            res = idwa.step(world.scan(), pose.to_local(goal[None])[0], world.velocity_robot, 0.05)
            world.advance(res.command, 0.05)
        pose, v = world.pose, world.velocity_world
        assert pose.theta == pytest.approx(final_yaw, abs=2 * DEG)
        assert math.atan2(v[1], v[0]) == pytest.approx(math.atan2(goal[1] - pose.y, goal[0] - pose.x), abs=2 * DEG)


@settings(max_examples=40)
@given(ranges=ranges_st, goal=st.tuples(st.floats(-4, 4), st.floats(-4, 4)),
       rule=st.sampled_from(["atan", "asin", "square"]))
def test_never_aims_into_a_line_blocked_within_d_s(ranges, goal, rule) -> None:
    p = IDWAParams(deflection=rule)
    scan = Scan.from_ranges(np.array(ranges))
    res = IDWA(p, LIMITS).step(scan, np.array(goal), np.zeros(3), 0.05)
    c = res.command
    if c.speed > 1e-9:
        direction = math.atan2(c.vy, c.vx)
        gap = np.abs((scan.angles - direction + math.pi) % (2 * math.pi) - math.pi)
        nearest = int(np.argmin(gap))
        assert scan.ranges[nearest] >= p.slow_distance, (direction, scan.ranges[nearest])


@settings(max_examples=200)
@given(d=st.floats(0.05, 3.0), angle=st.floats(-3.14, 3.14), r=st.floats(0.1, 0.4))
def test_square_cone_edges_by_brute_force(d, angle, r) -> None:
    """The square rule's cone edges against an exact sweep test: moving along a heading inside
    the cone, the body (half-side r) sweeps over the point; outside it does not. The sweep test
    is the slab method (the times at which the point, seen from the moving body, lies within
    each pair of faces), independent of the rule's corner angles."""
    p = d * np.array([math.cos(angle), math.sin(angle)])
    cw, ccw = deflection(d, angle, r, DEFLECTIONS.index("square"))
    if max(abs(p[0]), abs(p[1])) <= r:
        assert cw == ccw == pytest.approx(math.pi / 2)
        return

    def hits(h: float) -> bool:  # some t >= 0 with |p - t u| <= r on both axes
        t_lo, t_hi = 0.0, math.inf
        for pi, ui in zip(p, (math.cos(h), math.sin(h))):
            if abs(ui) < 1e-15:
                if abs(pi) > r:
                    return False
                continue
            a, b = sorted(((pi - r) / ui, (pi + r) / ui))
            t_lo, t_hi = max(t_lo, a), min(t_hi, b)
        return t_lo <= t_hi

    eps = 1e-6
    if cw < math.pi / 2 - eps:
        assert not hits(angle + cw + eps) and hits(angle + cw - eps)
    if ccw < math.pi / 2 - eps:
        assert not hits(angle - ccw - eps) and hits(angle - ccw + eps)


def test_fig17_the_area_closer_to_the_target_comes_first() -> None:
    # Three obstacles at 1.5 m leave two wide areas inside window I: one centred near +24 deg, one
    # near -33 deg. The target at +5 deg: the +24 deg area is closer and is chosen, whatever
    # the other one's width.
    lines = {float(a): 1.5 for a in range(-15, 10, 3)}      # ahead, -15..+9 deg
    lines.update({float(a): 1.5 for a in range(39, 60, 3)})  # left, 39..57 deg
    lines.update({float(a): 1.5 for a in range(-60, -50, 3)})  # right, -60..-51 deg
    dbg = IDWA(IDWAParams(), LIMITS).plan(scan_with(lines), 3.0 * np.array([math.cos(5 * DEG), math.sin(5 * DEG)]),
                                          np.zeros(3), 0.05)
    w = dbg.window1
    wide = [a for a in w.areas if a.wide_enough]
    assert len(wide) >= 2
    chosen = w.areas[w.chosen]
    assert 9 * DEG < chosen.heading < 39 * DEG  # inside the left area
    assert chosen.cost == min(a.cost for a in wide)


# ------------------------------------------------------------------ at speed (ours: braking.rule="braking")

FAST = VelocityLimits(max_speed=1.0, max_accel=1.0)


def test_braking_distance_worked_by_hand() -> None:
    from omnilab.planning.idwa.stages import braking_distance, braking_speed

    # 1 m/s, 1 m/s^2, reaction = one 0.05 s period + 0.05 s latency: 1 * 0.1 + 1 / 2 = 0.6 m
    assert braking_distance(1.0, 1.0, 0.1) == pytest.approx(0.6)
    # and back: the speed that stops within 0.6 m is 1 m/s; within 0.1 m: sqrt(0.01 + 0.2) - 0.1
    assert braking_speed(0.6, 1.0, 0.1) == pytest.approx(1.0)
    assert braking_speed(0.1, 1.0, 0.1) == pytest.approx(math.sqrt(0.21) - 0.1)
    assert braking_speed(0.0, 1.0, 0.1) == 0.0


def test_braking_rule_stretches_d_s_and_window_two_by_hand() -> None:
    # Two obstacles at +-24..27 deg, 0.9 m: within the +-30 deg ahead cone, the way between them open.
    scan = scan_with({24.0: 0.9, 27.0: 0.9, -24.0: 0.9, -27.0: 0.9})
    goal, v_now = np.array([3.0, 0.0]), np.array([1.0, 0.0, 0.0])
    paper = IDWAParams(speed=1.0, braking=Braking(latency=0.05))
    fast = paper.replace(braking=Braking("braking", latency=0.05))
    d_paper = IDWA(paper, FAST).plan(scan, goal, v_now, 0.05)
    d_fast = IDWA(fast, FAST).plan(scan, goal, v_now, 0.05)
    assert d_paper.theta_Vnew == pytest.approx(0.0) and d_fast.theta_Vnew == pytest.approx(0.0)
    assert d_fast.ahead_distance == pytest.approx(0.9)
    # the paper: 0.9 m ahead is beyond d_s = 0.6 m: full speed
    assert d_paper.speed == pytest.approx(1.0)
    # braking: d_s + b(1 m/s) = 0.6 + 0.6 = 1.2 m; 0.9 m lies (0.9 - 0.3) / (1.2 - 0.3) of the way
    assert d_fast.speed == pytest.approx(0.08 + (1.0 - 0.08) * (0.9 - 0.3) / (1.2 - 0.3))
    # window II reaches 0.85 m + b(|v_now| = 1 m/s) = 1.45 m, window I stays at 2.5 m
    assert d_paper.window2.distance == pytest.approx(0.85)
    assert d_fast.window2.distance == pytest.approx(1.45)
    assert d_fast.window1.distance == pytest.approx(2.5)


def test_speed_drops_before_a_sharp_turn_by_hand() -> None:
    # Moving forward at 1 m/s, the goal to the left (90 deg): the velocity must turn by 90 deg,
    # a change of 2 v sin(45 deg); at 1 m/s^2 within 0.3 s only v <= 0.3 / (2 sin 45 deg) = 0.212 m/s.
    p = IDWAParams(speed=1.0, speed_drops=SpeedDrops(turn_time=0.3))
    dbg = IDWA(p, FAST).plan(Scan.from_ranges(np.full(N, np.inf)), np.array([0.0, 3.0]), np.array([1.0, 0, 0]), 0.05)
    assert dbg.theta_Vnew == pytest.approx(math.pi / 2)
    assert dbg.speed == pytest.approx(0.3 / (2 * math.sin(math.pi / 4)))
    straight = IDWA(p, FAST).plan(Scan.from_ranges(np.full(N, np.inf)), np.array([3.0, 0.0]), np.array([1.0, 0, 0]),
                                  0.05)
    assert straight.speed == pytest.approx(1.0)  # no turn, no slowing


@pytest.mark.parametrize("distance", [2.0, 0.5, 0.2])
def test_goal_slowdown_by_hand(distance) -> None:
    # An empty field, the goal straight ahead: the speed that stops at the goal,
    # a (sqrt(t^2 + 2 D / a) - t) with a = 1 m/s^2 and t = one 0.05 s period.
    p = IDWAParams(speed=1.0, speed_drops=SpeedDrops(goal_slowdown=True))
    dbg = IDWA(p, FAST).plan(Scan.from_ranges(np.full(N, np.inf)), np.array([distance, 0.0]), np.zeros(3), 0.05)
    assert dbg.speed == pytest.approx(min(1.0, math.sqrt(0.05**2 + 2 * distance) - 0.05))


def test_goal_slowdown_stops_at_the_destination_in_the_simulator() -> None:
    # The real base (pymunk) at 1 m/s towards a goal 2 m ahead on an empty field: with the
    # slowdown it stops on the goal; without, it is still at full speed when it passes it.
    # (The base trails its commands: the velocity window, taken from the measured velocity,
    # brakes at about 0.6 m/s^2, so the rule counts on half of max_accel.)
    from omnilab.sim.field import Layout
    from omnilab.sim.world import World

    goal = np.array([0.0, 0.0])
    for slowdown in (True, False):
        world = World(Layout(np.zeros((0, 2)), np.zeros(0), seed=0), start=Pose2(-2.0, 0.0, 0.0), seed=0)
        idwa = IDWA(IDWAParams(speed=1.0, speed_drops=SpeedDrops(goal_slowdown=slowdown),
                               braking=Braking(brake_fraction=0.5), boundary_as_obstacle=False), FAST)
        closest, speed_there = math.inf, 0.0
        for _ in range(100):  # 5 s at 20 Hz
            pose = world.pose
            res = idwa.step(world.scan(), pose.to_local(goal[None])[0], world.velocity_robot, 0.05)
            world.advance(res.command, 0.05)
            gap = math.hypot(world.pose.x - goal[0], world.pose.y - goal[1])
            if gap < closest:
                closest, speed_there = gap, float(np.hypot(*world.velocity_world[:2]))
        if slowdown:
            assert closest < 0.06 and speed_there < 0.1
            assert math.hypot(world.pose.x, world.pose.y) < 0.06  # and stays there
        else:
            assert speed_there > 0.8


# ------------------------------------------------------------------ ours: path speed (the free run)


def _swept_free_run(px: float, py: float, heading: float, big: float, r: float, step: float = 1e-4) -> float:
    """The free run by brute force: slide the square (half-side ``big``) along ``heading`` in small
    steps until the point lies within it (the rule for a point already within it: counted at 0
    only when it lies ahead of the body's front extent ``r (|cos| + |sin|)``)."""
    ux, uy = math.cos(heading), math.sin(heading)
    inside = abs(px) <= big and abs(py) <= big
    if inside:
        return 0.0 if px * ux + py * uy >= r * (abs(ux) + abs(uy)) else math.inf
    for k in range(int(4.0 / step)):
        t = k * step
        if abs(px - t * ux) <= big and abs(py - t * uy) <= big:
            return t
    return math.inf


def test_free_run_worked_by_hand() -> None:
    from omnilab.planning.idwa.stages import free_run

    r, m = 0.225, 0.05
    # A point 1 m straight ahead: the grown front face (0.275 m) meets it after 0.725 m.
    d, a = _points([(1.0, 0.0)])
    assert free_run(d, a, 0.0, r, m) == pytest.approx(0.725)
    # 0.5 m to the left of the path, 1 m ahead: beyond the band (0.275 m): never met.
    d, a = _points([(1.0, 0.5)])
    assert free_run(d, a, 0.0, r, m) == math.inf
    # ... but moving at 30 deg towards it: the slabs x: [(1 - .275)/cos30, (1 + .275)/cos30] =
    # [0.837, 1.472] and y: [(0.5 - .275)/sin30, (0.5 + .275)/sin30] = [0.45, 1.55]: it enters at 0.837.
    assert free_run(d, a, math.radians(30), r, m) == pytest.approx(0.725 / math.cos(math.radians(30)))
    # Diagonally (45 deg), a point at (1, 1): the grown corner meets it after (1 - 0.275) sqrt 2.
    d, a = _points([(1.0, 1.0)])
    assert free_run(d, a, math.pi / 4, r, m) == pytest.approx((1 - 0.275) * math.sqrt(2))
    # A box face 3 cm beside the body (within the margin) is passed, one 2 cm ahead of it is hit at 0.
    d, a = _points([(x, 0.255) for x in np.linspace(-0.2, 0.2, 9)])
    assert free_run(d, a, 0.0, r, m) == math.inf
    d, a = _points([(0.245, y) for y in np.linspace(-0.2, 0.2, 9)])
    assert free_run(d, a, 0.0, r, m) == 0.0
    # the nearest of several, and unmeasured lines do not count
    d, a = _points([(1.0, 0.0), (0.6, -0.1), (2.0, 0.1)])
    assert free_run(np.append(d, np.inf), np.append(a, 0.3), 0.0, r, m) == pytest.approx(0.6 - 0.275)
    assert free_run(np.full(4, np.inf), np.zeros(4), 0.0, r, m) == math.inf


@settings(max_examples=60, deadline=None)
@given(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(-math.pi, math.pi))
def test_free_run_is_the_swept_square(px, py, heading) -> None:
    from omnilab.planning.idwa.stages import free_run

    d, a = _points([(px, py)])
    if d[0] < 1e-6:
        return
    got, want = free_run(d, a, heading, 0.225, 0.05), _swept_free_run(px, py, heading, 0.275, 0.225)
    if math.isinf(want) and not math.isinf(got):
        # the stepped slide missed it: only a graze, where the square at free_run's time touches the point
        ux, uy = math.cos(heading), math.sin(heading)
        assert max(abs(px - got * ux), abs(py - got * uy)) == pytest.approx(0.275, abs=1e-6)
    else:
        assert got == pytest.approx(want, abs=2e-4)


def test_path_speed_brakes_for_what_is_on_the_path_only() -> None:
    from omnilab.planning.idwa.params import PathSpeed

    # Two boxes beside the way at +-27 deg, 0.9 m (0.41 m beside the path: beyond the 0.275 m band),
    # and the goal 3 m straight ahead at 1 m/s. The slow zone (braking rule) slows for them; the
    # free run sees an open path and keeps 1 m/s.
    scan = scan_with({24.0: 0.9, 27.0: 0.9, -24.0: 0.9, -27.0: 0.9})
    goal, v_now = np.array([3.0, 0.0]), np.array([1.0, 0.0, 0.0])
    zones = IDWAParams(speed=1.0, braking=Braking("braking", latency=0.05))
    free = zones.replace(path_speed=PathSpeed("free_run", margin=0.05, stop_gap=0.1))
    assert IDWA(zones, FAST).plan(scan, goal, v_now, 0.05).speed < 0.7
    d = IDWA(free, FAST).plan(scan, goal, v_now, 0.05)
    assert d.free_run == math.inf and d.speed == pytest.approx(1.0)
    # A wall across the path at x = 1.2 m, the goal 0.3 m before it (so the windows, which stop at the
    # goal distance plus r, leave the heading straight): the free run is 1.2 - 0.275 = 0.925 m, the
    # speed the braking speed of 0.925 - 0.3 m (stop_gap 0.3) at 1 m/s^2 with t_r = 0.1 s:
    # sqrt(0.01 + 1.25) - 0.1 = 1.022, capped at 1. At 0.95 m: the run 0.675 m, 0.375 m to stop:
    # sqrt(0.01 + 0.75) - 0.1 = 0.772 m/s.
    # (The braking rule is off here: its window II, stretched by b(|v_now|), would see the wall; the
    # box behind bounds the free area, which would otherwise be the whole circle.)
    free = IDWAParams(speed=1.0, braking=Braking(latency=0.05), path_speed=PathSpeed("free_run", 0.05, 0.3))
    for dist, want in ((1.2, 1.0), (0.95, math.sqrt(0.01 + 0.75) - 0.1)):
        wall = scan_with({**{float(a): dist / math.cos(a * DEG) for a in range(-12, 15, 3)},
                          **{float(a): 0.4 for a in range(168, 195, 3)}})
        d = IDWA(free, FAST).plan(wall, np.array([dist - 0.3, 0.0]), v_now, 0.05)
        assert d.theta_Vnew == pytest.approx(0.0)
        assert d.free_run == pytest.approx(dist - 0.275)
        assert d.speed == pytest.approx(want)


def test_path_speed_along_both_counts_where_the_body_goes_now() -> None:
    from omnilab.planning.idwa.params import PathSpeed

    # Moving at 1 m/s to the left (+y) towards a box 0.6 m away there, the goal straight ahead with
    # nothing in between: along the heading the run is free; along the velocity it is
    # 0.6 - 0.225 = 0.375 m (margin 0), and "both" takes that: braking speed of 0.375 - 0.1 m.
    scan = scan_with({84.0: 0.6 / math.cos(6 * DEG), 87.0: 0.6 / math.cos(3 * DEG), 90.0: 0.6,
                      93.0: 0.6 / math.cos(3 * DEG), 96.0: 0.6 / math.cos(6 * DEG)})
    goal, v_now = np.array([3.0, 0.0]), np.array([0.0, 1.0, 0.0])
    p = IDWAParams(speed=1.0, braking=Braking(latency=0.05), path_speed=PathSpeed("free_run", 0.0, 0.1))
    heading = IDWA(p, FAST).plan(scan, goal, v_now, 0.05)
    both = IDWA(p.replace(path_speed=PathSpeed("free_run", 0.0, 0.1, "both")), FAST).plan(scan, goal, v_now, 0.05)
    assert heading.theta_Vnew == pytest.approx(0.0) and both.theta_Vnew == pytest.approx(0.0)
    assert heading.free_run == math.inf and heading.speed == pytest.approx(1.0)
    assert both.free_run == pytest.approx(0.375)
    assert both.speed == pytest.approx(math.sqrt(0.01 + 2 * 0.275) - 0.1)


def test_path_speed_off_is_the_slow_zone() -> None:
    from omnilab.planning.idwa.params import PathSpeed

    # "zones" (the default) is the rule it replaces: bit for bit the same decision, no free run.
    scan = scan_with({24.0: 0.9, 27.0: 0.9, -24.0: 0.9, -27.0: 0.9, 3.0: 1.6})
    p = IDWAParams(speed=1.0, braking=Braking("braking", latency=0.05))
    a = IDWA(p, FAST).plan(scan, np.array([3.0, 0.2]), np.array([0.8, 0.1, 0.0]), 0.05)
    b = IDWA(p.replace(path_speed=PathSpeed("zones", margin=0.2, stop_gap=0.3)), FAST).plan(
        scan, np.array([3.0, 0.2]), np.array([0.8, 0.1, 0.0]), 0.05)
    assert a.speed == b.speed and np.array_equal(a.v_desired, b.v_desired) and math.isnan(b.free_run)
    with pytest.raises(ParamsError, match="rule must be one of"):
        PathSpeed("corridor")
    with pytest.raises(ParamsError, match="stop_gap"):
        PathSpeed("free_run", stop_gap=-0.1)


def _seed129_scans() -> tuple[Scan, Scan, np.ndarray]:
    """Seed 129 (exact sensor) where SPA at 0.25 m/s loops: at A window I sees a narrow area
    (about 15 deg) beside the box ahead; 0.1 m further, at B, it has gone."""
    from omnilab.sim.field import generate_layout

    lay = generate_layout(129)
    out = []
    for x, y in ((-1.47, 0.58), (-1.38, 0.63)):
        pose = Pose2(x, y, 0.0)
        r, b = exact_ranges(lay, pose, line_angles(N))
        out.append((Scan.from_ranges(r, b), pose.to_local(lay.field.destination[None])[0]))
    return out[0][0], out[1][0], out[0][1]


def test_widening_hysteresis_breaks_the_seed_129_limit_cycle() -> None:
    from omnilab.planning.methods import load_method_params

    a, b, goal = _seed129_scans()
    tuned = load_method_params("spa").idwa
    # The staged sequence of the loop: the narrow area seen for 6 frames, gone for 4, and again.
    staged = ([a] * 6 + [b] * 4) * 4
    # The paper's rule widens at once and turns back at once: window I flips with every change.
    paper = IDWA(tuned.replace(widening=Widening(1, 1)), LIMITS)
    flips = [paper.plan(s, goal, np.array([0.2, 0.0, 0.0]), 0.05).window1.widened for s in staged]
    assert flips == [s is b for s in staged]  # widened exactly on the frames without the area
    first_a = paper.plan(a, goal, np.zeros(3), 0.05).window1
    assert not first_a.widened and first_a.areas[first_a.chosen].n_lines * 3 <= 18  # the narrow area
    # With the hysteresis (10 frames to widen, 20 to turn back) the 4-frame gaps widen nothing ...
    hyst = IDWA(tuned.replace(widening=Widening(10, 20)), LIMITS)
    assert not any(hyst.plan(s, goal, np.array([0.2, 0.0, 0.0]), 0.05).window1.widened for s in staged)
    # ... 10 frames in a row without it do; then it turns back only after 20 frames with the area.
    hyst.reset()
    seq = [b] * 12 + [a] * 5 + [b] + [a] * 22
    widened = [hyst.plan(s, goal, np.array([0.2, 0.0, 0.0]), 0.05).window1.widened for s in seq]
    expect = [False] * 9 + [True] * 3 + [True] * 5 + [True] + [True] * 19 + [False] * 3
    assert widened == expect


# ------------------------------------------------------------------ ours: crossed edges


@pytest.mark.parametrize(("rule", "expected"), [
    ("middle", lambda lo, hi, dr, dl: 0.5 * (lo + hi)),
    ("nearer", lambda lo, hi, dr, dl: lo),  # the right obstacle is the nearer
    ("weighted", lambda lo, hi, dr, dl: (lo * dl + hi * dr) / (dl + dr)),
])
def test_crossed_edges_by_hand(rule, expected) -> None:
    from omnilab.planning.idwa.areas import CROSSED_RULES, GEOMETRY, area_geometry

    # Five free lines (0, 3, ..., 12 deg from the first), one line of each obstacle beside them:
    # right at -3 deg, 0.3 m; left at 15 deg, 0.6 m. Eq. 14's atan rule with r = 0.275 m: lo =
    # -3 deg + atan(0.275 / 0.3) = 39.5 deg, hi = 15 deg - atan(0.275 / 0.6) = -9.6 deg: crossed.
    d = np.full(N, 4.0)
    d[9], d[15] = 0.3, 0.6
    g = np.empty(1, dtype=GEOMETRY)[0]
    area_geometry(g, d, 10, 5, 1, 1, 0.0, 3 * DEG, 0.275, DEFLECTIONS.index("atan"), CROSSED_RULES.index(rule))
    lo, hi = -3 * DEG + math.atan(0.275 / 0.3), 15 * DEG - math.atan(0.275 / 0.6)
    assert lo > hi
    assert g["lo"] == g["hi"] == pytest.approx(expected(lo, hi, 0.3, 0.6))


def _points(pts) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    return np.hypot(pts[:, 0], pts[:, 1]), np.arctan2(pts[:, 1], pts[:, 0])


def test_face_guard_slides_along_a_box_face_by_hand() -> None:
    from omnilab.planning.idwa.stages import guard_velocity

    # A box face 0.30 m left of the centre, within the left face's span (x in [-0.2, 0.2]): the
    # gap is 0.30 - 0.225 = 0.075 m, so with 0.15 s the body may close at 0.5 m/s: (0.3, 0.8)
    # keeps its forward 0.3 m/s and slides, (0.3, 0.5); moving away or along it is not touched.
    d, a = _points([(x, 0.30) for x in np.linspace(-0.2, 0.2, 41)])
    assert guard_velocity(np.array([0.3, 0.8]), d, a, 0.225, 0.15) == pytest.approx([0.3, 0.5])
    for v in ([0.3, 0.4], [0.9, 0.0], [0.2, -0.6]):
        assert guard_velocity(np.array(v), d, a, 0.225, 0.15) == pytest.approx(v)
    # A box corner diagonally ahead left at (0.325, 0.325): 0.1 m beyond the body's corner on
    # each axis, gap 0.1 sqrt(2) = 0.1414 m along n = (1, 1) / sqrt(2); with 0.2 s the corner may
    # close at 0.707 m/s. Straight ahead at 1 m/s closes at exactly that; (0.8, 0.8) closes at
    # 1.131 m/s and loses 0.424 m/s along n: (0.5, 0.5).
    d, a = _points([(0.325, 0.325)])
    assert guard_velocity(np.array([1.0, 0.0]), d, a, 0.225, 0.2) == pytest.approx([1.0, 0.0])
    assert guard_velocity(np.array([0.8, 0.8]), d, a, 0.225, 0.2) == pytest.approx([0.5, 0.5])


@settings(max_examples=100, deadline=None)
@given(pts=st.lists(st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)), min_size=1, max_size=12),
       v=st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)), time=st.floats(0.05, 0.5))
def test_face_guard_never_closes_faster_than_the_gap_allows(pts, v, time) -> None:
    from omnilab.planning.idwa.stages import guard_velocity

    r = 0.225
    d, a = _points(pts)
    out = guard_velocity(np.array(v), d, a, r, time)
    assert np.linalg.norm(out) <= np.linalg.norm(v) + 1e-9
    for x, y in np.asarray(pts, dtype=float):  # the gap to each point, by its own vector
        o = np.array([math.copysign(max(abs(x) - r, 0.0), x), math.copysign(max(abs(y) - r, 0.0), y)])
        gap = float(np.linalg.norm(o))
        if gap > 1e-9:
            assert float(out @ (o / gap)) <= gap / time + 1e-9


def every_line_guard(v, d, angles, r, time, passes=4):
    """The face guard over every measured line (the form guard_velocity had before it looked
    only at the lines near enough to bind): the reference it is held to bit for bit."""
    from omnilab.geometry import polar_to_cartesian

    v = np.asarray(v, dtype=float).copy()
    d = np.asarray(d, dtype=float)
    ok = np.isfinite(d)
    x, y = polar_to_cartesian(d[ok], np.asarray(angles)[ok]).T
    ox, oy = np.sign(x) * np.maximum(np.abs(x) - r, 0.0), np.sign(y) * np.maximum(np.abs(y) - r, 0.0)
    g = np.hypot(ox, oy)
    keep = (g > 0.0) & (g < (math.hypot(v[0], v[1]) + 1e-9) * time)
    if not keep.any():
        return v
    g, n = g[keep], np.column_stack([ox[keep], oy[keep]]) / g[keep, None]
    cap = g / time
    for _ in range(passes):
        excess = n @ v - cap
        k = int(np.argmax(excess))
        if excess[k] <= 1e-12:
            return v
        v = v - excess[k] * n[k]
    closing = n @ v
    worst = np.max(np.where(closing > 1e-12, closing / cap, 0.0))
    return v / worst if worst > 1.0 else v


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), speed=st.floats(0.0, 1.5), time=st.floats(0.05, 0.5),
       r=st.sampled_from([0.1, 0.225, 0.3]))
def test_face_guard_is_the_every_line_guard_to_the_last_bit(seed, speed, time, r) -> None:
    """On scans of boxes near the body (120 lines, some unmeasured): the same velocity, bit for bit."""
    from omnilab.planning.idwa.stages import guard_velocity
    from omnilab.scan import shared_line_angles

    rng = np.random.default_rng(seed)
    a = shared_line_angles(120)
    d = rng.uniform(0.2, 1.2, 120) * np.where(rng.random(120) < 0.5, 1.0, rng.uniform(1.0, 4.0, 120))
    d[rng.random(120) < 0.3] = np.inf
    phi = rng.uniform(-math.pi, math.pi)
    v = np.array([speed * math.cos(phi), speed * math.sin(phi)])
    assert np.array_equal(guard_velocity(v, d, a, r, time), every_line_guard(v, d, a, r, time))
