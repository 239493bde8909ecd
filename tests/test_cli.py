"""The ``omnilab`` command line: help for every option, the demo's recording, one trial."""

import subprocess
import sys

import pytest

from omnilab import viz
from omnilab.cli import build_parser, main


def _subparsers(parser):
    for action in parser._actions:
        if action.__class__.__name__ == "_SubParsersAction":
            return action.choices
    return {}


def test_every_option_of_every_command_has_help():
    subs = _subparsers(build_parser())
    assert {"demo", "challenge", "table2", "sweep", "config", "base", "robot", "camera"} <= set(subs)
    todo = [(name, sub) for name, sub in subs.items()]
    while todo:  # nested commands too (omnilab base jog ...)
        name, sub = todo.pop()
        for action in sub._actions:
            assert action.help, f"omnilab {name}: option {action.option_strings or action.dest} has no help"
        todo += [(f"{name} {n}", s) for n, s in _subparsers(sub).items()]


def test_help_runs_as_a_console_command():
    out = subprocess.run([sys.executable, "-m", "omnilab.cli", "table2", "--help"], capture_output=True,
                         text=True, check=True).stdout
    for option in ("--trials", "--perception", "--workers", "--scheduler", "--out"):
        assert option in out


def test_top_level_help_lists_every_command_without_the_heavy_imports():
    """``omnilab --help`` names every command with the help line its parser has, and imports
    neither numpy nor numba (cli.OTHER_COMMANDS, cli.COMMAND_HELP: its lazy imports)."""
    from omnilab.cli import commands_parser

    full = {name: action.help for action in build_parser()._actions if action.__class__.__name__ ==
            "_SubParsersAction" for name, action in zip(action.choices, action._choices_actions)}
    light = {name: action.help for action in commands_parser()._actions if action.__class__.__name__ ==
             "_SubParsersAction" for name, action in zip(action.choices, action._choices_actions)}
    assert light == full
    code = ("import sys; from omnilab.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('numpy', 'numba', 'cv2') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "table2" in out and out.strip().splitlines()[-1] == "[]"


def test_bad_method_is_refused_by_name(capsys):
    with pytest.raises(SystemExit):
        main(["table2", "--methods", "spa,teleport"])
    assert "teleport" in capsys.readouterr().err


def test_challenge_prints_metrics_and_writes_the_png(tmp_path, capsys):
    png = tmp_path / "t.png"
    assert main(["challenge", "--method", "straight", "--seed", "1", "--set", "time_limit=2", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "outcome: " in out and "path_length: " in out
    assert png.stat().st_size > 1000


def test_demo_recording_verifies_and_holds_camera_markers_and_field(tmp_path, capsys):
    # A short demo (3 s of simulated time): the calibration, then SPA in camera mode.
    assert main(["demo", "--out", str(tmp_path), "--set", "time_limit=3", "--image-every", "2"]) == 0
    out = capsys.readouterr().out
    assert "calibration: 192 markers" in out and "outcome: " in out
    rrd = tmp_path / "demo.rrd"
    assert (tmp_path / "demo_trajectory.png").stat().st_size > 1000
    rerun = [sys.executable, "-m", "rerun"]
    res = subprocess.run([*rerun, "rrd", "verify", str(rrd)], capture_output=True, text=True)
    text = res.stdout + res.stderr
    # ``rrd verify`` exits 0 even on a file that is no recording: read what it says.
    assert "1 file verified without error" in text, text
    entities = viz.recorded_entities(rrd)
    for needed in ("/camera/image", "/calibration/image", "/calibration/markers/detected", "/calibration/annulus", "/camera/scan_lines",
                   "/field/obstacles", "/field/lines", "/field/robot/footprint", "/field/path/0", "/robot/scan",
                   "/robot/idwa/window1", "/robot/idwa/areas_I", "/robot/apf/force"):
        assert needed in entities, f"{needed} missing from the demo recording: {sorted(entities)}"


def test_sweep_runs_every_point_of_the_grid_on_the_same_seeds(tmp_path, capsys):
    assert main(["sweep", "--set", "range_noise=0,0.05", "--set", "speed=0.5,1", "--trials", "1",
                 "--methods", "straight", "--workers", "1", "--set", "time_limit=1", "--out", str(tmp_path),
                 "--no-progress"]) == 0
    out = capsys.readouterr().out
    for label in ("range_noise=0,speed=0.5:", "range_noise=0,speed=1:", "range_noise=0.05,speed=0.5:",
                  "range_noise=0.05,speed=1:"):
        assert label in out
    assert len(list(tmp_path.glob("sweep_*_exact.csv"))) == 4


def test_sweep_over_the_speed_draws_the_speed_curve(tmp_path, capsys):
    """GoStraight on an empty field (seed 0 has boxes, so on the box-free layout file): the curve's
    times are the closed form of an accelerate-then-cruise run, v / a + (d - v^2 / 2a) / v."""
    import numpy as np

    from omnilab.sim.field import Layout

    empty = tmp_path / "empty.yaml"
    Layout(np.zeros((0, 2)), np.zeros(0)).save(empty)
    png = tmp_path / "curve.png"
    assert main(["sweep", "--set", "speed=0.5,1.0", "--trials", "1", "--methods", "straight",
                 "--workers", "1", "--set", "limits.max_accel=2.0", "--set", f"layout.file={empty}",
                 "--out", str(tmp_path), "--no-progress", "--figure", str(png)]) == 0
    out = capsys.readouterr().out
    assert png.stat().st_size > 1000
    table = (tmp_path / "speed_curve.md").read_text()
    assert "| method | 0.5 m/s | 1 m/s |" in table and "max_accel 2 m/s^2" in table
    row = next(line for line in table.splitlines() if line.startswith("| straight"))
    d = 4.2 - 0.15
    for v, cell in zip((0.5, 1.0), row.strip("|").split("|")[1:]):
        expected = v / 2.0 + (d - v * v / 4.0) / v
        assert cell.strip().startswith("100 % [")
        # within the motors' lag (0.05 s), one control period (0.05 s) and the cell's rounding
        assert float(cell.split(";")[1].split("s,")[0]) == pytest.approx(expected, abs=0.15)
    assert "speed_curve_figure:" in out


@pytest.mark.parametrize("argv, needle", [
    (["table2", "--trials", "0"], "--trials must be >= 1"),
    (["table2", "--workers", "0"], "--workers must be >= 1"),
    (["challenge", "--seed", "-1"], "--seed must be >= 0"),
    (["challenge", "--set", "idwa.far_distanc=3"], "planner.idwa.far_distanc"),
    (["challenge", "--set", "nonsense=3"], "--set nonsense: no such field"),
    (["challenge", "--config", "/nonexistent/run.yaml"], "--config /nonexistent/run.yaml: no such file"),
    (["demo", "--calibration", "/nonexistent/cal.json"], "--calibration /nonexistent/cal.json: no such file"),
    (["challenge", "--set", "idwa.speed=0.9"], "the speed is set once"),
    (["sweep", "--methods", "straight"], "give at least one --set KEY=V1,V2"),
    (["sweep", "--methods", "straight", "--set", "latency=0,0.1", "--figure", "x.png"], "over the speed alone"),
])
def test_cli_errors_are_one_line_naming_the_option_with_status_2(argv, needle):
    done = subprocess.run([sys.executable, "-m", "omnilab", *argv], capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    assert needle in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_debug_shows_the_traceback():
    done = subprocess.run([sys.executable, "-m", "omnilab", "--debug", "challenge", "--set", "nonsense=3"],
                          capture_output=True, text=True)
    assert done.returncode != 0 and "Traceback" in done.stderr


def test_bad_run_files_are_refused_with_the_file_and_the_field(tmp_path):
    cases = {
        "unknown.yaml": ("method: spa\nplanner:\n  idwa:\n    far_distanse: 3\n", "planner.idwa.far_distanse"),
        "dup.yaml": ("speed: 0.3\nspeed: 0.4\n", "duplicate key 'speed' (line 2)"),
        "type.yaml": ("timing:\n  control_rate: fast\n", "timing.control_rate must be a number"),
        "method.yaml": ("method: bug2\n", "unknown method 'bug2'"),
        "list.yaml": ("- 1\n- 2\n", "expected a mapping at top level"),
    }
    for name, (text, needle) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        done = subprocess.run([sys.executable, "-m", "omnilab", "config", "show", "--config", str(path)],
                              capture_output=True, text=True)
        assert done.returncode == 2 and needle in done.stderr, (name, done.stderr)
        assert name in done.stderr or name == "method.yaml", (name, done.stderr)


def test_config_show_prints_a_file_that_reruns_the_same_configuration(tmp_path):
    from omnilab.runfile import config_hash, load_run_config

    out = subprocess.run([sys.executable, "-m", "omnilab", "config", "show", "--method", "apf", "--speed", "0.5",
                          "--set", "apf.safe_distance=0.7", "--set", "latency=0.1"],
                         capture_output=True, text=True, check=True).stdout
    path = tmp_path / "run.yaml"
    path.write_text(out)
    cfg = load_run_config(path)
    assert cfg.method == "apf" and cfg.speed == 0.5 and cfg.limits.max_speed == 0.5
    assert cfg.planner.apf.safe_distance == 0.7 and cfg.planner.apf.speed == 0.5
    assert cfg.timing.latency == 0.1
    again = load_run_config(None, [("method", "apf"), ("speed", 0.5), ("apf.safe_distance", 0.7),
                                   ("latency", 0.1)])
    assert config_hash(cfg) == config_hash(again)


@pytest.mark.parametrize("delay", [0.1, 0.3, 0.8, 2.0])
def test_ctrl_c_during_start_up_exits_130_without_a_traceback(delay: float) -> None:
    """SIGINT while ``omnilab robot run`` still imports its modules, warms up or has just begun
    (a dry run against the emulator that would last 30 s): exit 130, no traceback, whatever the
    moment."""
    import signal
    import time

    p = subprocess.Popen([sys.executable, "-m", "omnilab", "robot", "run", "--port", "emulate", "--camera", "sim",
                          "--seconds", "30", "--dry-run", "--no-record"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         # as from a terminal: a test run started in the background inherits SIGINT
                         # ignored, which omnilab rightly keeps ignored
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    if p.returncode != 130 and "KeyboardInterrupt" in err and "/omnilab/" not in err:  # pragma: no cover - a loaded machine
        # the interpreter was still starting (site, runpy) when the signal came: CPython's own
        # KeyboardInterrupt, before a line of omnilab ran (its package import is trivial for that)
        pytest.skip(f"SIGINT {delay} s after the start landed in the interpreter's own start-up")
    assert p.returncode == 130, err
    assert "Traceback" not in err and "error" not in err, err
