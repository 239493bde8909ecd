"""omnilab tune: the search-space parser, the simulator's problem, a study on a quadratic with a
known optimum (the same study, pruning and report code as the simulator's), pruning."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from tune_support import OPTIMUM, QuadProblem, quadratic  # noqa: E402

from omnilab.runfile import load_run_config  # noqa: E402
from omnilab.table2 import wilson_interval  # noqa: E402
from omnilab.tune import (  # noqa: E402
    SpaceError,
    StudySpec,
    evaluate,
    parse_constraint,
    parse_dim,
    parse_seeds,
    parse_space,
    run_study,
    storage_url,
)
from omnilab.tune.report import pick_best, write_report  # noqa: E402
from omnilab.tune.sim import SimProblem, straight_run_time  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

# -- the search space ---------------------------------------------------------------------------


def test_space_entries_of_every_kind():
    d = parse_dim("idwa.near_distance=0.5:1.2")
    assert (d.kind, d.low, d.high, d.log, d.step) == ("float", 0.5, 1.2, False, None)
    d = parse_dim("apf.beta_omni=0.5:4:log")
    assert (d.kind, d.low, d.high, d.log) == ("float", 0.5, 4.0, True)
    assert isinstance(d.high, float)  # "4" is the end of a float range here
    d = parse_dim("idwa.min_free_run=2:8")
    assert (d.kind, d.low, d.high) == ("int", 2, 8)
    d = parse_dim("idwa.widen_after=1:40:log")
    assert (d.kind, d.log) == ("int", True)
    d = parse_dim("idwa.clearance=0.02:0.1:0.01")
    assert (d.kind, d.step) == ("float", 0.01)
    d = parse_dim("idwa.crossed.rule=middle,nearer")
    assert (d.kind, d.choices) == ("categorical", ("middle", "nearer"))
    assert parse_dim("x=true,false,0.5,2").choices == (True, False, 0.5, 2)
    # the distributions optuna gets
    assert parse_dim("a=1:9:2").distribution().step == 2
    assert parse_dim("a=0.5:4:log").distribution().log
    # text round trip
    for text in ("a.b=0.5:1.2", "a=0.5:4:log", "a=2:8", "a=0.02:0.1:0.01", "a=middle,nearer"):
        assert parse_dim(parse_dim(text).text) == parse_dim(text)


@pytest.mark.parametrize("text, part", [
    ("idwa.near_distance", "expected KEY=LOW:HIGH"),
    ("=0.5:1", "must be a dotted field path"),
    ("idwa..x=0:1", "must be a dotted field path"),
    ("idwa.near_distance=", "no values after '='"),
    ("idwa.near_distance=1.2:0.5", "low (1.2) must be below high (0.5)"),
    ("idwa.near_distance=0.5:0.5", "low (0.5) must be below high (0.5)"),
    ("idwa.near_distance=a:1", "the low end 'a' is not a number"),
    ("idwa.near_distance=0:nan", "the high end 'nan' is not a finite number"),
    ("apf.beta_omni=0:4:log", "a log scale needs low > 0"),
    ("apf.beta_omni=0.5:4:lg", "the third part 'lg' must be 'log' or a step"),
    ("apf.beta_omni=0.5:4:1:2", "a range is LOW:HIGH"),
    ("apf.beta_omni=0.5::4", "a range is LOW:HIGH"),
    ("idwa.clearance=0:0.1:0.5", "the step (0.5) is wider than the range"),
    ("idwa.clearance=0:0.1:-0.01", "the step must be a number > 0"),
    ("idwa.crossed.rule=middle,,nearer", "an empty value in the list"),
    ("idwa.crossed.rule=middle,middle", "a value is listed twice"),
    ("idwa.crossed.rule=[a,b]", "cannot read the value"),
])
def test_space_errors_name_the_entry_and_the_bad_part(text, part):
    with pytest.raises(SpaceError) as err:
        parse_dim(text)
    msg = str(err.value)
    assert part in msg, msg
    assert text.split("=")[0] in msg or not text.split("=")[0]


def test_a_study_file_space_and_the_command_line():
    dims = parse_space(["b=1,2"], {"a": "0.5:1", "b": [3, 4], "c": {"low": 1, "high": 5, "int": True}})
    assert [d.key for d in dims] == ["a", "b", "c"]
    assert dims[1].choices == (1, 2)  # the command line replaces the file's entry
    assert dims[2].kind == "int" and dims[0].kind == "float"
    with pytest.raises(SpaceError, match="given more than once"):
        parse_space(["a=0:1", "a=0:2"])
    with pytest.raises(SpaceError, match="the search space is empty"):
        parse_space([])
    with pytest.raises(SpaceError, match=r"space.c: unknown keys \['lo'\]"):
        parse_space(data={"c": {"lo": 1, "high": 2}})


def test_seeds_and_constraints():
    assert parse_seeds("1000-1003") == (1000, 1001, 1002, 1003)
    assert parse_seeds("0-2,7") == (0, 1, 2, 7)
    assert parse_seeds([5, 6]) == (5, 6)
    for bad, part in (("9-3", "ends before it starts"), ("1,1", "listed twice"), ("a-b", "'a-b' is not a seed")):
        with pytest.raises(SpaceError, match=part):
            parse_seeds(bad)
    c = parse_constraint("contact_rate@speed=0.25<=0")
    assert (c.measure, c.condition, c.op, c.limit, c.name) == ("contact_rate", "speed=0.25", "<=", 0.0,
                                                                "contact_rate@speed=0.25")
    assert c.violation(0.0) == 0.0 and c.violation(0.05) == pytest.approx(0.05)
    c = parse_constraint("success_rate >= 0.95")
    assert c.condition == "" and c.violation(0.97) == pytest.approx(-0.02)
    with pytest.raises(SpaceError, match="expected MEASURE<=LIMIT"):
        parse_constraint("contact_rate=0")
    with pytest.raises(SpaceError, match="the limit 'x' is not a number"):
        parse_constraint("contact_rate<=x")


def test_the_simulators_problem_refuses_what_makes_no_run():
    p = SimProblem(load_run_config(ROOT / "data" / "runs" / "spa_base_1.0.yaml"), ("speed=0.25",))
    ok = p.check([parse_dim("idwa.near_distance=1:2"), parse_dim("idwa.min_free_run=2:6")], [])
    assert ok[0].kind == "float" and ok[0].low == 1.0  # an integer range of a float field
    assert ok[1].kind == "int"
    cases = [
        ("idwa.no_such_field=0:1", "no such field"),
        ("idwa.min_free_run=2.5:6", "idwa.min_free_run is an integer field"),
        ("idwa.crossed.rule=0:1", "is 'middle', not a number"),
        ("idwa.crossed.rule=middle,sideways", "the value 'sideways' makes no valid run"),
        ("idwa.near_distance=-1:1", "the value -1.0 makes no valid run"),
    ]
    for text, part in cases:
        with pytest.raises(SpaceError) as err:
            p.check([parse_dim(text)], [])
        assert part in str(err.value) and text in str(err.value), str(err.value)
    with pytest.raises(SpaceError, match="no measure 'contacts'"):
        p.check([], [parse_constraint("contacts<=0")])
    with pytest.raises(SpaceError, match="the condition 'speed=0.5' is not run"):
        p.check([], [parse_constraint("contact_rate@speed=0.5<=0")])


def test_straight_run_limit_against_a_stepped_profile():
    # hand-worked: 4.2 m at 1 m/s and 2.5 m/s^2 from rest to rest: 0.4 s up, 0.4 s down (0.4 m),
    # 3.8 m at 1 m/s: 4.6 s (the figure); 1 m at 1 m/s and 0.5 m/s^2 never cruises.
    assert straight_run_time(4.2, 1.0, 2.5) == pytest.approx(4.6)
    assert straight_run_time(1.0, 1.0, 0.5) == pytest.approx(2 * math.sqrt(2.0))
    for d, v, a in ((4.2, 1.25, 2.5), (0.3, 1.0, 2.5), (4.2, 0.25, 1.0)):
        # an independent answer: step a bang-cruise-bang profile at 0.1 ms
        dt, x, s, t, braking = 1e-4, 0.0, 0.0, 0.0, False
        while not (braking and s == 0.0):
            braking = braking or s * s / (2 * a) >= d - x
            s = max(0.0, s - a * dt) if braking else min(v, s + a * dt)
            x += s * dt
            t += dt
        assert x == pytest.approx(d, abs=2e-3)
        assert straight_run_time(d, v, a) == pytest.approx(t, abs=2e-3)


# -- a study on a quadratic ------------------------------------------------------------------


def quad_spec(name="q", **kw):
    base = dict(space=parse_space(["x=-1.0:1.0", "y=-1.0:1.0"]), seeds=parse_seeds("0-7"),
                validation_seeds=parse_seeds("100-119"), objectives=("loss",), chunk=2, prune_below=0.5,
                startup=6)
    return StudySpec(name, **{**base, **kw})


def finished(study):
    return [(t.number, t.state.name, t.params, t.values) for t in study.trials if t.state.is_finished()]


def test_a_study_finds_the_quadratics_optimum_and_writes_its_report(tmp_path):
    spec = quad_spec()
    storage = storage_url(tmp_path / "study.db")
    run = run_study(QuadProblem(), spec, storage, tmp_path, trials=40, batch={"workers": 1}, progress=False)
    assert run.ran == 40 and run.failed == 0 and not run.interrupted
    assert run.pruned > 0  # candidates far from the optimum failed their first layouts
    report = write_report(run.study, spec, QuadProblem(), storage, tmp_path, batch={"workers": 1})
    best = report.best
    assert best["values"]["loss"] == pytest.approx(quadratic(best["params"]["x"], best["params"]["y"]))
    assert best["values"]["loss"] < 0.02
    assert abs(best["params"]["x"] - OPTIMUM[0]) < 0.15 and abs(best["params"]["y"] - OPTIMUM[1]) < 0.1
    # the best is the minimum of every finished candidate's loss (pruned ones excluded)
    done = [c for c in report.candidates if c["state"] == "complete"]
    assert best["values"]["loss"] == min(c["values"]["loss"] for c in done)
    assert all(c["state"] == "complete" for c in report.front)
    # provenance: the study, its storage, seeds, space and sampler seed
    prov = json.loads((tmp_path / "best_provenance.json").read_text())
    assert (prov["study"], prov["storage"], prov["tuning_seeds"], prov["validation_seeds"]) == (
        "q", storage, "0-7", "100-119")
    assert prov["space"] == ["x=-1:1", "y=-1:1"] and prov["sampler_seed"] == 0
    assert json.loads((tmp_path / "best.json").read_text())["params"] == best["params"]
    # validation on seeds the study never ran, with the Wilson interval of its successes
    (val,) = report.validation
    k = round(val["measures"]["success_rate"] * 20)
    assert val["measures"]["n"] == 20
    assert (val["measures"]["success_lo"], val["measures"]["success_hi"]) == pytest.approx(wilson_interval(k, 20))
    assert set(report.importances["loss"]) == {"x", "y"}
    assert sum(report.importances["loss"].values()) == pytest.approx(1.0)
    front = json.loads((tmp_path / "front.json").read_text())
    assert [c["number"] for c in front["front"]] == [c["number"] for c in report.front]
    # the figures (drawn by the caller: tune does not import viz)
    from omnilab.viz.tuning import tuning_figures

    figures = tuning_figures(report, tmp_path)
    assert set(figures) == {"history_png", "importances_png"}  # one objective: no front to draw
    for path in figures.values():
        assert path.stat().st_size > 5000 and path.read_bytes()[:4] == b"\x89PNG"


def test_the_same_sampler_seed_gives_the_same_study(tmp_path):
    a = run_study(QuadProblem(), quad_spec(), storage_url(tmp_path / "a.db"), tmp_path / "a", trials=12,
                  batch={"workers": 1}, progress=False)
    b = run_study(QuadProblem(), quad_spec(), storage_url(tmp_path / "b.log"), tmp_path / "b", trials=12,
                  batch={"workers": 1}, progress=False)  # and a journal file gives the same
    c = run_study(QuadProblem(), quad_spec(sampler_seed=1), storage_url(tmp_path / "c.db"), tmp_path / "c",
                  trials=12, batch={"workers": 1}, progress=False)
    assert finished(a.study) == finished(b.study)
    assert finished(a.study) != finished(c.study)


def test_a_study_continues_only_with_its_settings_and_goes_further(tmp_path):
    storage = storage_url(tmp_path / "study.db")
    first = run_study(QuadProblem(), quad_spec(), storage, tmp_path, trials=5, batch={"workers": 1}, progress=False)
    kept = finished(first.study)
    more = run_study(QuadProblem(), quad_spec(), storage, tmp_path, trials=9, batch={"workers": 1}, progress=False)
    assert more.ran == 4 and finished(more.study)[:5] == kept
    straight = run_study(QuadProblem(), quad_spec(), storage_url(tmp_path / "s.db"), tmp_path / "s", trials=9,
                         batch={"workers": 1}, progress=False)
    assert finished(straight.study) == finished(more.study)  # resumed = ran straight through
    with pytest.raises(SpaceError, match=r"other settings \(spec.seeds differ\)"):
        run_study(QuadProblem(), quad_spec(seeds=parse_seeds("0-9")), storage, tmp_path, trials=10,
                  batch={"workers": 1}, progress=False)
    with pytest.raises(SpaceError, match="give a budget"):
        run_study(QuadProblem(), quad_spec(), storage, tmp_path, batch={"workers": 1})


def test_the_spec_refuses_what_cannot_be_a_study():
    with pytest.raises(SpaceError, match="must differ from the tuning seeds; both hold 5"):
        quad_spec(validation_seeds=(5, 100))
    with pytest.raises(SpaceError, match="cmaes optimises one objective"):
        quad_spec(sampler="cmaes", objectives=("loss", "success_lo"))
    with pytest.raises(SpaceError, match="--prune-below must lie in"):
        quad_spec(prune_below=1.5)


def test_cmaes_runs_the_same_study_code(tmp_path):
    run = run_study(QuadProblem(), quad_spec(sampler="cmaes", startup=1, prune_below=None),
                    storage_url(tmp_path / "s.db"), tmp_path, trials=25, batch={"workers": 1}, progress=False)
    best = min(t.value for t in run.study.trials if t.value is not None)
    assert best < 0.05 and run.pruned == 0


# -- pruning ---------------------------------------------------------------------------------------


def test_pruning_stops_a_failing_candidate_after_its_first_chunk(tmp_path):
    seeds = parse_seeds("0-19")
    chunks = [seeds[i:i + 4] for i in range(0, 20, 4)]
    seen = []
    t0 = time.perf_counter()
    ev = evaluate(QuadProblem(sleep=0.1), {"x": 2.0, "y": 1.0}, chunks, tmp_path / "bad", prune_below=0.9,
                  batch={"workers": 2}, on_chunk=lambda i, m: seen.append((i, m["n"], m["success_hi"])))
    pruned_time = time.perf_counter() - t0
    # every layout fails: after 4 the 95 % upper bound is 0.49 < 0.9
    assert ev.pruned and ev.layouts == 4 and seen == [(0, 4.0, pytest.approx(wilson_interval(0, 4)[1]))]
    assert ev.measures["success_rate"] == 0.0
    # the batch was stopped: it kept fewer than all 20 rows (the workers ran ahead a little at most)
    rows = [json.loads(line) for line in (tmp_path / "bad" / "trials.jsonl").read_text().splitlines()]
    assert 4 <= sum("key" in r for r in rows) < 20
    t0 = time.perf_counter()
    ev = evaluate(QuadProblem(sleep=0.1), dict(zip("xy", OPTIMUM)), chunks, tmp_path / "good", prune_below=0.9,
                  batch={"workers": 2})
    full_time = time.perf_counter() - t0
    assert not ev.pruned and ev.layouts == 20 and len(ev.chunks) == 5 and ev.measures["success_rate"] == 1.0
    # the good candidate's intermediate values: its success interval narrows chunk by chunk
    assert [c["success_lo"] for c in ev.chunks] == pytest.approx([wilson_interval(4 * k, 4 * k)[0] for k in range(1, 6)])
    assert pruned_time < full_time


def test_a_resumed_candidate_decides_from_its_kept_rows(tmp_path):
    """A pruned candidate run again (its batch file holds its first chunk) prunes at once."""
    chunks = [(0, 1, 2, 3), (4, 5, 6, 7)]
    first = evaluate(QuadProblem(), {"x": 2.0, "y": 1.0}, chunks, tmp_path, prune_below=0.9, batch={"workers": 1})
    t0 = time.perf_counter()
    again = evaluate(QuadProblem(sleep=5.0), {"x": 2.0, "y": 1.0}, chunks, tmp_path, prune_below=0.9,
                     batch={"workers": 1})
    assert time.perf_counter() - t0 < 2.0  # no job ran (each would sleep 5 s)
    assert (again.pruned, again.layouts, again.measures) == (first.pruned, first.layouts, first.measures)


def test_pruned_candidates_are_recorded_and_never_on_the_front(tmp_path):
    spec = quad_spec(prune_below=0.9)
    run = run_study(QuadProblem(), spec, storage_url(tmp_path / "s.db"), tmp_path, trials=20,
                    batch={"workers": 1}, progress=False)
    pruned = [t for t in run.study.trials if t.state.name == "PRUNED"]
    assert pruned and len(pruned) == run.pruned
    for t in pruned:
        assert t.user_attrs["layouts"] < 8
        assert t.user_attrs["chunks"][-1]["success_hi"] < 0.9
        # every earlier chunk was above the threshold, or it would have stopped there
        assert all(c["success_hi"] >= 0.9 for c in t.user_attrs["chunks"][:-1])
        assert t.intermediate_values  # single objective: Optuna's intermediate values too
    report = write_report(run.study, spec, QuadProblem(), storage_url(tmp_path / "s.db"), tmp_path,
                          validate_best=False)
    assert not {c["number"] for c in report.front} & {t.number for t in pruned}


def test_pick_best_is_lexicographic_over_the_objectives():
    front = [{"number": 0, "values": {"a": 0.9, "b": 1.2}}, {"number": 1, "values": {"a": 0.95, "b": 1.3}},
             {"number": 2, "values": {"a": 0.95, "b": 1.1}}]
    assert pick_best(front, ("a", "b"), ("maximize", "minimize"))["number"] == 2
    assert pick_best(front, ("b", "a"), ("minimize", "maximize"))["number"] == 2
    assert pick_best(front, ("b",), ("maximize",))["number"] == 1
    assert pick_best([], ("a",), ("maximize",)) is None


# -- the command line -----------------------------------------------------------------------------


@pytest.mark.parametrize("argv, part", [
    (["--space", "idwa.near_distance=1.2:0.5", "--trials", "1"], "low (1.2) must be below high (0.5)"),
    (["--space", "idwa.nope=0:1", "--trials", "1"], "no such field planner.idwa.nope"),
    (["--space", "apf.beta_omni=0:4:log", "--trials", "1"], "a log scale needs low > 0"),
    (["--space", "apf.beta_omni=0.5:4", "--constraint", "contacts<0", "--trials", "1"], "expected MEASURE<=LIMIT"),
    (["--space", "apf.beta_omni=0.5:4"], "give a budget"),
    (["--space", "apf.beta_omni=0.5:4", "--trials", "1", "--timeout", "2x"], "--timeout '2x'"),
    (["--space", "apf.beta_omni=0.5:4", "--trials", "1", "--objective", "speed"], "--objective speed: not a measure"),
    (["--space", "apf.beta_omni=0.5:4", "--trials", "1", "--storage", "study.txt"], "--storage study.txt: a storage is"),
    (["--space", "apf.beta_omni=0.5:4", "--trials", "1", "--seeds", "5-1"], "--seeds: the range '5-1' ends before"),
])
def test_command_line_errors_are_one_line_naming_the_bad_part(argv, part, tmp_path, capsys):
    from omnilab.cli import main

    assert main(["tune", "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("omnilab tune: error:") and part in err and "\n" not in err, err


@pytest.mark.slow
def test_omnilab_tune_end_to_end_and_its_report(tmp_path, capsys):
    from omnilab.cli import main
    from omnilab.runfile import config_hash

    out = tmp_path / "study"
    study_file = tmp_path / "study.yaml"
    study_file.write_text(f"config: {ROOT / 'data' / 'runs' / 'spa_base_1.0.yaml'}\n"
                          "set: [time_limit=10]\nspace: {idwa.speed_drops.turn_time: '0.1:0.4', apf.beta_omni: '0.25:2:log'}\n"
                          "seeds: 1000-1001\nvalidation_seeds: '3000'\nstartup: 1\nchunk: 1\n")
    assert main(["tune", str(study_file), "--trials", "2", "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "candidate 0: done" in printed and "best: candidate" in printed
    for name in ("candidates.csv", "front.csv", "front.json", "importances.json", "best.yaml",
                 "best_provenance.json", "validation.md", "history.png", "front.png", "importances.png"):
        assert (out / name).stat().st_size > 0, name
    prov = json.loads((out / "best_provenance.json").read_text())
    assert prov["study"] == "study" and prov["tuning_seeds"] == "1000-1001" and prov["validation_seeds"] == "3000"
    best = load_run_config(out / "best.yaml")  # a run file for --config, provenance in its comments
    assert best.trial.time_limit == 10 and best.speed == 1.0
    assert config_hash(best) == config_hash(SimProblem(load_run_config(
        ROOT / "data" / "runs" / "spa_base_1.0.yaml", ["time_limit=10"])).config(prov["params"]))
    (out / "front.json").unlink()
    assert main(["tune", "--report", str(out), "--workers", "1"]) == 0  # rewritten from the storage
    assert json.loads((out / "front.json").read_text())["study"] == "study"
    # again with a larger budget: the study goes on from its storage
    assert main(["tune", str(study_file), "--trials", "3", "--workers", "1", "--out", str(out), "--no-progress",
                 "--no-validate"]) == 0
    assert "this run: 1 candidates finished" in capsys.readouterr().out


def test_the_committed_study_file_makes_a_valid_study():
    """data/runs/spa_1.0_study.yaml (the two-hour study) parses, and every dimension
    and constraint makes a valid run of its base."""
    import argparse

    from omnilab.cli import build_parser
    from omnilab.tune.cli import _resolve, _spec

    args = build_parser().parse_args(["tune", str(ROOT / "data" / "runs" / "spa_1.0_study.yaml")])
    assert isinstance(args, argparse.Namespace)
    m = _resolve(args)
    spec = _spec(m, m["name"])
    problem = SimProblem(load_run_config(m["config"], m.get("set") or []), ("speed=1.25",))
    space = problem.check(spec.space, spec.constraints)
    assert len(space) == 9 and spec.validation_seeds == tuple(range(3000, 3200))
    assert not set(spec.seeds) & set(spec.validation_seeds)
    assert problem.base_values(space)["idwa.face_guard.time"] == 0.1  # spa.yaml's ...
    from omnilab.tune.study import base_point

    assert base_point(space, problem.base_values(space)) is not None  # ... the first candidate
    assert m["out"] == ROOT / "data" / "runs" / "../../out/tune/spa_1.0"


def test_the_window_study_file_makes_a_valid_study():
    """data/runs/spa_window_1.0_study.yaml (the study of spa_tuned_1.0.yaml) parses, its base is
    spa_path_1.0.yaml with the window around the last command, its base is its first candidate,
    and its tuning seeds are disjoint from both validation sets (3000-3199, 5000-5199)."""
    from omnilab.cli import build_parser
    from omnilab.tune.cli import _resolve, _spec
    from omnilab.tune.study import base_point

    m = _resolve(build_parser().parse_args(["tune", str(ROOT / "data" / "runs" / "spa_window_1.0_study.yaml")]))
    spec = _spec(m, m["name"])
    base = load_run_config(m["config"], m.get("set") or [])
    assert base.planner.window_origin == "commanded" and base.planner.idwa.path_speed.rule == "free_run"
    problem = SimProblem(base, ("speed=1.25",))
    space = problem.check(spec.space, spec.constraints)
    assert len(space) == 7 and spec.objectives[0] == "time_ratio"
    assert base_point(space, problem.base_values(space)) is not None
    assert not set(spec.seeds) & (set(range(3000, 3200)) | set(range(5000, 5200)))
