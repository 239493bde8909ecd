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
    assert set(subs) == {"demo", "challenge", "table2", "sweep", "camera"}
    subs = dict(subs) | {f"camera {k}": v for k, v in _subparsers(subs["camera"]).items()}
    for name, sub in subs.items():
        for action in sub._actions:
            assert action.help, f"omnilab {name}: option {action.option_strings or action.dest} has no help"


def test_help_runs_as_a_console_command():
    out = subprocess.run([sys.executable, "-m", "omnilab.cli", "table2", "--help"], capture_output=True,
                         text=True, check=True).stdout
    for option in ("--trials", "--perception", "--workers", "--scheduler", "--out"):
        assert option in out


def test_bad_method_is_refused_by_name(capsys):
    with pytest.raises(SystemExit):
        main(["table2", "--methods", "spa,teleport"])
    assert "teleport" in capsys.readouterr().err


def test_challenge_prints_metrics_and_writes_the_png(tmp_path, capsys):
    png = tmp_path / "t.png"
    assert main(["challenge", "--method", "straight", "--seed", "1", "--time-limit", "2", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "outcome: " in out and "path_length: " in out
    assert png.stat().st_size > 1000


def test_demo_recording_verifies_and_holds_camera_markers_and_field(tmp_path, capsys):
    # A short demo (3 s of simulated time): the calibration, then SPA in camera mode.
    assert main(["demo", "--out", str(tmp_path), "--time-limit", "3", "--image-every", "2"]) == 0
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
                   "/field/obstacles", "/field/lines", "/field/robot/footprint", "/field/path", "/robot/scan",
                   "/robot/idwa/window1", "/robot/idwa/areas_I", "/robot/apf/force"):
        assert needed in entities, f"{needed} missing from the demo recording: {sorted(entities)}"


def test_sweep_runs_every_point_on_the_same_seeds(tmp_path, capsys):
    assert main(["sweep", "noise", "--trials", "1", "--methods", "straight", "--workers", "1",
                 "--time-limit", "1", "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    for label in ("noise=0:", "noise=0.02:", "noise=0.05:", "noise=0.1:"):
        assert label in out
    assert len(list(tmp_path.glob("sweep_noise_*.csv"))) == 8  # table + trials per point
