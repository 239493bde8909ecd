"""Closed-loop trials on the run loop, their metrics, Table 2 aggregation from trial rows."""

import csv
import json
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from omnilab.geometry import box_corners, points_in_polygons, segment_distance
from omnilab.planning.base import Command, PlanResult, VelocityLimits
from omnilab.runfile import RunConfig
from omnilab.sim.field import Layout
from omnilab.sim.metrics import (
    TrialMetrics,
    efficiency_word,
    footprint_clearance,
    min_footprint_clearance,
    oscillation,
    path_length,
    stability_word,
    turning_per_metre,
)
from omnilab.sim.trial import SimRun, TrialJob, TrialResult, run_jobs_rows, run_trial, trial_jobs
from omnilab.table2 import aggregate, table2, table_from_rows, wilson_interval, write_table2


def cfg(method: str = "straight", speed: float = 1.0, seed: int = 0, **trial) -> RunConfig:
    """A run of ``method`` at ``speed``; ``trial``/``timing``/``noise`` fields by name."""
    c = RunConfig(method=method, speed=speed).with_seed(seed)
    for section in ("trial", "timing", "noise"):
        part = getattr(c, section)
        mine = {k: v for k, v in trial.items() if k in part.__dataclass_fields__}
        if mine:
            c = c.replace(**{section: part.replace(**mine)})
    return c


FAST = cfg(time_limit=8.0)


def empty_layout() -> Layout:
    return Layout(np.zeros((0, 2)), np.zeros(0), seed=0)


def one_box(x: float = 0.0, y: float = 0.0) -> Layout:
    return Layout(np.array([[x, y]]), np.zeros(1), seed=0)


class Fixed:
    """A planner that always asks for the same command."""

    name = "fixed"

    def __init__(self, vx: float, vy: float, limits: VelocityLimits | None = None) -> None:
        self.limits = limits or VelocityLimits(max_speed=1.0)
        self.command = Command(vx, vy, 0.0)

    def reset(self) -> None:
        pass

    def step(self, scan, goal_robot, velocity_robot, dt):
        return PlanResult(self.command)


# --- metrics against hand-worked answers --------------------------------------------------------

def test_wilson_interval_holds_the_observed_rate_exactly():
    # 10 of 10 gave hi = 0.9999999999999999 < 1.0 and a figure's error bar of negative length
    for n in range(1, 301):
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_interval_matches_the_quadratic_it_solves():
    # Wilson's interval is the set of p with (phat - p)^2 <= z^2 p (1 - p) / n: solve the quadratic.
    z = 1.959963984540054
    for k, n in [(19, 20), (18, 20), (8, 20), (0, 20), (20, 20), (190, 200), (1, 3)]:
        phat = k / n
        a = 1 + z * z / n
        b = -(2 * phat + z * z / n)
        c = phat * phat
        roots = np.sort(np.roots([a, b, c]).real)
        lo, hi = wilson_interval(k, n)
        assert lo == pytest.approx(max(roots[0], 0.0), abs=1e-9)
        assert hi == pytest.approx(min(roots[1], 1.0), abs=1e-9)
    # Published example values (95 %): 19/20 -> [0.764, 0.991], 0/20 -> [0, 0.161].
    assert wilson_interval(19, 20) == pytest.approx((0.7639, 0.9911), abs=1e-4)
    assert wilson_interval(0, 20) == pytest.approx((0.0, 0.1611), abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError):
        wilson_interval(5, 4)


def test_clearance_of_axis_aligned_and_turned_footprints():
    obstacle = box_corners(np.array([[1.0, 0.0]]), np.array([0.45, 0.45]), np.zeros(1))
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, np.pi / 4], [0.55, 0.0, 0.0], [1.0, 0.2, 0.3]])
    d = footprint_clearance(poses, 0.45, obstacle)
    half_diag = 0.45 / math.sqrt(2)
    assert d[0] == pytest.approx(1.0 - 0.45)
    assert d[1] == pytest.approx(1.0 - 0.225 - half_diag)
    assert d[2] == pytest.approx(0.0, abs=1e-12)  # edges touch
    assert d[3] == 0.0  # overlapping
    assert np.isinf(footprint_clearance(poses, 0.45, np.zeros((0, 4, 2)))).all()


def every_pair_clearance(poses, robot_size, obstacle_corners):
    """The reference: every footprint edge against every obstacle edge at every pose (the form
    footprint_clearance had before it measured only the obstacles that can be the nearest)."""
    robot = box_corners(poses[:, :2], np.array([robot_size, robot_size]), poses[:, 2])
    obs = np.asarray(obstacle_corners, dtype=float)
    r0, r1 = robot, np.roll(robot, -1, axis=1)
    o0, o1 = obs, np.roll(obs, -1, axis=1)
    d = segment_distance(r0[:, None, :, None], r1[:, None, :, None], o0[None, :, None], o1[None, :, None])
    inside = points_in_polygons(robot[:, 0], obs) | points_in_polygons(obs[:, 0], robot).T
    return np.where(inside, 0.0, d.min(axis=(2, 3))).min(axis=1)


@given(st.integers(0, 2**32 - 1), st.integers(1, 60), st.integers(1, 12), st.sampled_from([0.1, 0.45, 1.0]),
       st.booleans())
def test_clearance_is_the_every_pair_minimum_to_the_last_bit(seed, n_poses, n_boxes, size, near):
    rng = np.random.default_rng(seed)
    if near:  # a path among boxes placed on it: overlaps, touches and near misses
        poses = np.cumsum(rng.normal(0.0, 0.05, (n_poses, 3)), axis=0)
        centres = poses[rng.integers(0, n_poses, n_boxes), :2] + rng.normal(0.0, 0.3, (n_boxes, 2))
    else:
        poses = np.column_stack([rng.uniform(-2.5, 2.5, n_poses), rng.uniform(-1.5, 1.5, n_poses),
                                 rng.uniform(-4.0, 4.0, n_poses)])
        centres = rng.uniform(-2.0, 2.0, (n_boxes, 2))
    boxes = box_corners(centres, rng.uniform(0.05, 0.6, (n_boxes, 2)), rng.uniform(-3.0, 3.0, n_boxes))
    every = every_pair_clearance(poses, size, boxes)
    assert np.array_equal(footprint_clearance(poses, size, boxes), every)
    assert min_footprint_clearance(poses, size, boxes) == every.min()  # a trial's min_clearance


@given(st.floats(0.2, 1.5), st.floats(0.3, 2.0))
def test_heading_rate_on_a_circle_is_speed_over_radius(speed, radius):
    t = np.linspace(0.0, 5.0, 501)
    phi = speed / radius * t
    v = np.column_stack([-speed * np.sin(phi), speed * np.cos(phi)])
    h, s = oscillation(t, v)
    assert h == pytest.approx(speed / radius, rel=1e-6)
    assert s == pytest.approx(0.0, abs=1e-9)


def test_turning_per_metre_of_a_straight_line_a_corner_and_a_circle():
    line = np.column_stack([np.linspace(0, 4, 9), np.zeros(9)])
    assert turning_per_metre(line) == pytest.approx(0.0, abs=1e-12)
    corner = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])  # one 90 degree turn in 4 m
    assert turning_per_metre(corner) == pytest.approx((np.pi / 2) / 4.0, rel=1e-6)
    t = np.linspace(0, 2 * np.pi, 2001)
    circle = 1.5 * np.column_stack([np.cos(t), np.sin(t)])  # curvature 1 / R
    assert turning_per_metre(circle) == pytest.approx(1 / 1.5, rel=0.02)


def test_straight_constant_speed_path_has_no_oscillation_and_its_length():
    t = np.linspace(0, 4, 41)
    v = np.tile([0.25, 0.0], (41, 1))
    assert oscillation(t, v) == (0.0, 0.0)
    assert path_length(np.array([[0, 0], [3, 4], [3, 5]])) == pytest.approx(6.0)


def test_paper_numbers_map_to_the_paper_words():
    # Efficiency = 4.2 m / distance of Table 2.
    assert efficiency_word(4.2 / 4.75) == "Excellent"
    assert efficiency_word(4.2 / 5.25) == "Great"
    assert efficiency_word(4.2 / 6.00) == "Good"
    assert efficiency_word(0.9, success=False) == "Worst"
    assert stability_word(0.1) == "Excellent"  # rad/m
    assert stability_word(5.0) == "Worst"
    assert stability_word(0.1, success=False) == "Worst"


# --- trials ---------------------------------------------------------------------------------------

def test_a_robot_driven_into_a_box_fails_with_the_contact_recorded():
    r = run_trial(FAST, layout=one_box(-1.0, 0.0))
    assert r.outcome == "contact" and not r.success
    assert r.metrics.contacts >= 1 and r.metrics.max_impulse > 0
    assert r.metrics.min_clearance == pytest.approx(0.0, abs=5e-3)
    # It stopped at the box: robot front (x + 0.225) at the box's near face (-1.225).
    assert r.poses[-1, 0] + 0.225 == pytest.approx(-1.225, abs=0.02)
    assert r.contacts[0].obstacle == 0
    assert math.isnan(r.metrics.path_efficiency)
    assert r.metrics.efficiency_word == "Worst"


def test_straight_run_on_an_empty_field_reaches_the_destination_in_the_expected_time():
    r = run_trial(FAST, layout=empty_layout())
    assert r.outcome == "success" and r.metrics.contacts == 0
    # Accelerate at 1 m/s^2 to 1 m/s (0.5 m in 1 s), then cruise: 4.2 - 0.15 m to go.
    dist = 4.2 - FAST.trial.goal_tolerance
    expected = 1.0 + (dist - 0.5) / 1.0
    assert r.metrics.time == pytest.approx(expected, abs=0.15)
    assert r.metrics.path_length == pytest.approx(dist, abs=0.03)
    # Efficiency counts the last tolerance to the destination: a straight run scores 1.
    assert r.metrics.path_efficiency == pytest.approx(1.0, abs=0.01)
    assert r.metrics.turning_per_m == pytest.approx(0.0, abs=1e-6)


def test_the_simulated_base_follows_the_run_files_limits():
    """The world's base is the run's: at 1.25 m/s with 2.5 m/s^2 a straight run accelerates for
    v / a = 0.5 s (0.3125 m), then cruises the rest of 4.2 - 0.15 m at 1.25 m/s (the base's own
    1 m/s and 1 m/s^2 would take 4.55 s)."""
    fast = cfg(speed=1.25).updated(("limits.max_accel", 2.5), ("limits.max_omega", 3.0),
                                   ("limits.max_alpha", 5.0))
    r = run_trial(fast, layout=empty_layout())
    robot = SimRun(fast).world.robot
    assert (robot.max_speed, robot.max_accel, robot.max_omega, robot.max_alpha) == (1.25, 2.5, 3.0, 5.0)
    dist = 4.2 - fast.trial.goal_tolerance
    v, a = 1.25, 2.5
    expected = v / a + (dist - v * v / (2 * a)) / v
    assert r.outcome == "success"
    assert r.metrics.time == pytest.approx(expected, abs=0.1)
    assert np.hypot(r.v_world[:, 0], r.v_world[:, 1]).max() == pytest.approx(1.25, abs=0.01)
    # the speed ramps at 2.5 m/s^2: 0.5 m/s after 0.2 s (plus the motors' lag of 0.05 s)
    t = r.times
    assert np.hypot(*r.v_world[np.searchsorted(t, 0.25 - 1e-9), :2]) == pytest.approx(0.5, abs=0.06)


def test_sideways_drive_crosses_the_boundary_and_standing_still_times_out():
    r = run_trial(FAST, layout=empty_layout(), planner=Fixed(0.0, 1.0))
    assert r.outcome == "boundary"
    # The footprint's left edge (y + 0.225) passed the line at 1.5 m.
    assert r.poses[-1, 1] + 0.225 >= 1.5 - 0.03
    r = run_trial(cfg(time_limit=1.0), layout=empty_layout(), planner=Fixed(0.0, 0.0))
    assert r.outcome == "timeout" and r.metrics.time == pytest.approx(1.0, abs=1e-6)
    # Standing still longer than stall_time is "stuck", declared stall_time after the start.
    r = run_trial(cfg(time_limit=5.0, stall_time=2.0), layout=empty_layout(), planner=Fixed(0.0, 0.0))
    assert r.outcome == "stuck" and r.metrics.time == pytest.approx(2.0, abs=1e-6)
    # Creeping at 0.04 m/s covers 0.08 m in 2 s: below 0.10 m, stuck; 0.06 m/s is not.
    p = cfg(time_limit=4.0, stall_time=2.0)
    assert run_trial(p, layout=empty_layout(), planner=Fixed(0.04, 0.0)).outcome == "stuck"
    assert run_trial(p, layout=empty_layout(), planner=Fixed(0.06, 0.0)).outcome == "timeout"


def test_latency_and_frame_rate_are_respected():
    p = cfg(time_limit=1.0, latency=0.3, camera_fps=10.0, control_rate=20.0)
    r = run_trial(p, layout=empty_layout())
    moving = r.commands[:-1, 0] > 0
    t = r.times[:-1]
    assert not moving[t < 0.3 - 1e-9].any() and moving[t >= 0.3 - 1e-9].all()
    assert r.frames == 11  # captures at 0, 0.1, ..., 1.0 s (the last as the time runs out)


def _run(job: TrialJob) -> TrialResult:
    return run_trial(job.config)


def test_same_seed_gives_the_same_trial_in_another_process():
    noisy = cfg(time_limit=8.0, range_noise=0.05, dropout=0.1)
    jobs = [TrialJob(noisy.with_seed(3)), TrialJob(noisy.with_seed(4))]
    here = [_run(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=2) as ex:
        there = list(ex.map(_run, jobs))
    assert all(a.same_as(b) for a, b in zip(here, there))
    assert not here[0].same_as(here[1])


def test_camera_trial_is_the_same_in_another_process():
    # Short, with pixel noise and uneven lighting: render -> vision -> SPA, all seeded.
    job = TrialJob(cfg("spa", 0.25, 11, time_limit=1.0, image_noise=4.0, lighting=0.3).replace(perception="camera"))
    here = _run(job)
    with ProcessPoolExecutor(max_workers=1) as ex:
        there = ex.submit(_run, job).result()
    assert here.frames == 16 and here.same_as(there)
    assert np.abs(here.commands).sum() > 0  # it did drive


def test_a_trial_that_raises_is_an_error_row_and_the_others_run():
    good = TrialJob(FAST.with_seed(1))
    bad = TrialJob(FAST.replace(layout=FAST.layout.replace(file="/nonexistent/layout.yaml")))
    rows = list(run_jobs_rows([bad, good]))
    assert rows[0]["status"] == "error" and "layout.yaml" in rows[0]["error"]
    assert rows[1]["status"] == "ok" and rows[1]["seed"] == 1
    assert rows[1]["key"] == good.key and rows[1]["config_hash"] == good.config_hash


# --- Table 2 aggregation --------------------------------------------------------------------------

def _fake(seed, outcome, time, length, h=0.2, contacts=0, clearance=0.1, turn=0.3):
    ok = outcome == "success"
    m = TrialMetrics(success=ok, time=time, path_length=length, straight_distance=4.2,
                     path_efficiency=4.2 / length if ok else float("nan"),
                     time_efficiency=16.8 / time if ok else float("nan"), contacts=contacts,
                     max_impulse=2.0 * contacts, min_clearance=clearance, turning_per_m=turn,
                     heading_rate_rms=h,
                     speed_change_rms=0.1, final_distance=0.1 if ok else 2.0)
    from dataclasses import asdict

    return {"key": f"spa/{seed}", "config_hash": "x", "status": "ok", "tag": "", "seed": seed,
            "method": "spa", "perception": "exact", "outcome": outcome, "metrics": asdict(m)}


def test_aggregation_against_hand_computed_values():
    trials = [_fake(0, "success", 18.0, 4.6), _fake(1, "success", 20.0, 5.0),
              _fake(2, "contact", 7.0, 1.0, h=0.5, contacts=1, clearance=0.0, turn=3.0),
              _fake(3, "success", 22.0, 4.9, clearance=0.3, turn=2.4, h=0.5)]
    row = aggregate("spa", trials)
    assert (row.n, row.successes, row.success_rate) == (4, 3, 0.75)
    assert (row.success_lo, row.success_hi) == pytest.approx(wilson_interval(3, 4))
    assert row.time_mean == pytest.approx(20.0)
    assert row.time_std == pytest.approx(2.0)  # sample std of 18, 20, 22
    assert row.distance_mean == pytest.approx(4.833333, abs=1e-6)
    assert row.distance_std == pytest.approx(np.sqrt(((4.6 - 4.8333333) ** 2 + (5 - 4.8333333) ** 2
                                                      + (4.9 - 4.8333333) ** 2) / 2), abs=1e-6)
    assert row.contact_rate == 0.25 and row.max_impulse_mean == 2.0
    assert row.clearance_median == pytest.approx(0.1)
    # Stability and efficiency over the three successful trials only.
    assert row.heading_rate_rms == pytest.approx((0.2 + 0.2 + 0.5) / 3)
    assert row.turning_per_m == pytest.approx((0.3 + 0.3 + 2.4) / 3)
    assert row.stability == "Great"  # 1.0 rad/m lies in (0.8, 1.2]
    assert row.path_efficiency == pytest.approx(np.mean([4.2 / 4.6, 4.2 / 5.0, 4.2 / 4.9]))
    none = aggregate("dwa", [_fake(0, "timeout", 60.0, 3.0)])
    assert none.successes == 0 and math.isnan(none.time_mean) and none.efficiency == "Worst"


def test_table_files_hold_our_numbers_and_the_papers(tmp_path):
    trials = [_fake(0, "success", 18.0, 4.6), _fake(1, "contact", 7.0, 1.0, contacts=1)]
    table = table_from_rows(trials, RunConfig(), methods=("spa",))
    paths = write_table2(table, tmp_path)
    rows = list(csv.DictReader(paths["csv"].open()))
    assert rows[0]["method"] == "spa" and float(rows[0]["success_rate"]) == 0.5
    assert float(rows[0]["paper_success_rate"]) == 0.95 and float(rows[0]["paper_time"]) == 19.0
    md = paths["markdown"].read_text()
    assert "50 % [" in md and "95 % (n=20)" in md and "4.75" in md
    assert len(list(csv.DictReader(paths["trials"].open()))) == 2
    assert "config_hash:" in paths["config"].read_text()


def test_success_rate_is_never_rounded_up_to_100():
    from omnilab.table2 import table2_markdown

    trials = [_fake(i, "success", 18.0, 4.6) for i in range(199)] + [_fake(199, "contact", 7.0, 1.0, contacts=1)]
    md = table2_markdown(table_from_rows(trials, RunConfig(), methods=("spa",)))
    assert "| 99.5 % [97, 100] (199/200) |" in md  # Wilson: [97.2, 99.9] %
    assert "| 0.5 / 0 / 0 / 0 % |" in md  # one contact in 200: not rounded down to 0


def test_trial_params_validate_by_name():
    from omnilab.params import ParamsError
    from omnilab.runfile import TimingParams, TrialParams

    with pytest.raises(ParamsError, match="latency"):
        TimingParams(latency=-0.1)
    with pytest.raises(ParamsError, match="perception"):
        RunConfig(perception="lidar")  # type: ignore[arg-type]
    with pytest.raises(ParamsError, match="localisation"):
        TrialParams(localisation="gps")  # type: ignore[arg-type]


def test_one_speed_sets_the_limit_and_every_cruise_speed_of_the_method():
    spa = RunConfig(method="spa", speed=0.7)
    assert spa.limits.max_speed == 0.7
    assert spa.planner.idwa.speed == 0.7 and spa.planner.apf.speed == 0.7
    assert spa.planner.idwa.far_distance == RunConfig().planner.idwa.far_distance  # nothing else moves
    planner = spa.build_planner()
    assert planner.limits.max_speed == 0.7
    # ... and reaches the trial: a faster run on the same layout arrives sooner.
    slow, fast = (run_trial(cfg("spa", v, 90001, time_limit=60.0)) for v in (0.25, 0.5))
    assert slow.success and fast.success and fast.metrics.time < 0.75 * slow.metrics.time


def test_odometry_localisation_without_noise_follows_the_true_run():
    true = run_trial(FAST, layout=empty_layout())
    odo = run_trial(cfg(time_limit=8.0, localisation="odometry"), layout=empty_layout())
    assert odo.outcome == "success"
    # Dead reckoning from quantised encoder counts drifts by well under a centimetre over 4 m.
    assert np.abs(odo.poses[-1, :2] - true.poses[-1, :2]).max() < 0.01


def test_odometry_localisation_gives_the_planner_the_odometry_velocity():
    from omnilab.loop import Hook

    class Velocities(Hook):
        def __init__(self):
            self.seen = []

        def step(self, step):
            self.seen.append(np.array(step.tick.velocity_robot))

    hook = Velocities()
    odo = run_trial(cfg(time_limit=3.0, localisation="odometry", odometry_count_noise=3.0), layout=empty_layout(),
                    hooks=[hook])
    seen = np.array(hook.seen)
    # The believed velocity is the encoders' (noisy counts), not the simulator's true one...
    t = odo.v_world[: len(seen), 0]
    assert not np.array_equal(seen[5:, 0], t[5:])
    # ... and still close to it once moving at 1 m/s (count noise of 3 counts in 0.05 s).
    assert np.abs(seen[-10:, 0] - 1.0).max() < 0.1


def test_sweep_tables_hold_only_their_own_points_trials():
    from omnilab.table2 import sweep

    tables = sweep(FAST, [("slow", [("speed", 0.5)]), ("fast", [("speed", 1.0)])], ("straight",), seeds=(1, 2),
                   workers=1)
    assert [label for label, _ in tables] == ["slow", "fast"]
    for speed, (_, t) in zip((0.5, 1.0), tables):
        assert sorted(int(r["seed"]) for r in t.trials) == [1, 2]
        assert t.config.speed == speed
    # Straight at the goal hits the same box on each seed; at twice the speed, sooner.
    slow, fast = ([r["metrics"]["time"] for r in sorted(t.trials, key=lambda r: r["seed"])] for _, t in tables)
    assert all(s > f + 0.2 for s, f in zip(slow, fast))


def test_table2_on_two_workers_equals_one_worker():
    one = table2(FAST, ("straight", "apf"), seeds=(5, 1, 3), workers=1)
    two = table2(FAST, ("straight", "apf"), seeds=(5, 1, 3), workers=2)
    key = lambda r: r["key"]  # noqa: E731
    a, b = sorted(one.trials, key=key), sorted(two.trials, key=key)
    assert [r["key"] for r in a] == [r["key"] for r in b]
    same = json.dumps  # NaN == NaN in their text
    assert all(same(x["metrics"]) == same(y["metrics"]) and x["outcome"] == y["outcome"] for x, y in zip(a, b))
    assert [j.key for j in trial_jobs(FAST, ("straight",), (5, 1))] == ["|straight|exact|5", "|straight|exact|1"]
