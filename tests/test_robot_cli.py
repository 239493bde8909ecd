"""``omnilab base ...`` end to end: an emulator process on a pty, jog and check against it."""

import os
import re
import subprocess
import sys
import time

import pytest

from omnilab.cli import main
from omnilab.robot.emulator import ControllerParams, Emulator

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_emulate_prints_its_port_and_jog_drives_it(capsys) -> None:
    env = dict(os.environ, PYTHONPATH=ROOT)
    emu = subprocess.Popen([sys.executable, "-m", "omnilab.cli", "base", "emulate", "--pty", "--seconds", "8"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = emu.stdout.readline()
        assert line.startswith("port: /dev/pts/"), line + emu.stderr.read()
        port = line.split()[1]
        assert main(["base", "jog", "--port", port, "--vx", "0.2", "--seconds", "0.6"]) == 0
        out = capsys.readouterr().out
        x = float(out.split("odometry: x ")[1].split()[0])
        assert 0.05 < x < 0.2  # 0.2 m/s for 0.6 s, less the motors' lag
    finally:
        emu.terminate()
        rest = emu.communicate(timeout=10)[0]
    assert "frames_received:" in rest and int(rest.split("frames_received: ")[1].split()[0]) > 20


def test_jog_refuses_a_command_beyond_the_limits(capsys) -> None:
    with Emulator() as em:
        assert main(["base", "jog", "--port", em.port, "--vx", "3.0", "--seconds", "0.2"]) == 2
        time.sleep(0.05)
        assert all(r.frame.is_stop for r in em.received())
    assert "beyond max_speed" in capsys.readouterr().err


@pytest.mark.parametrize("wired_ok", [True, False])
def test_check_reports_the_wiring(wired_ok, capsys) -> None:
    ctrl = ControllerParams() if wired_ok else ControllerParams(encoder_sign=(1, -1, 1))
    with Emulator(params=ctrl) as em:
        code = main(["base", "check", "--port", em.port, "--spin", "0.4"])
    out = capsys.readouterr().out
    if wired_ok:
        assert code == 0 and "wiring: ok" in out
    else:
        assert code == 1 and "wheel 1 (channel 1)" in out and "reversed" in out and "encoder_sign=(1, 1, 1)" not in out


def test_a_jog_on_a_port_where_no_controller_answers_says_the_base_never_drove(capsys) -> None:
    # loop:// sends our own command frames back: bytes arrive, but never an encoder frame
    assert main(["base", "jog", "--port", "loop://", "--vx", "0.1", "--seconds", "0.4"]) == 1
    err = capsys.readouterr().err
    assert "never drove" in err and "0 encoder frames" in err


def test_missing_port_is_a_clear_error(capsys) -> None:
    assert main(["base", "jog", "--port", "/dev/ttyNOPE9", "--seconds", "0.1"]) == 2
    assert "/dev/ttyNOPE9" in capsys.readouterr().err


def test_robot_run_dry_run_on_the_emulated_robot_is_recorded(capsys, tmp_path) -> None:
    from omnilab.recording import read_recording

    path = tmp_path / "robot.mcap"
    code = main(["robot", "run", "--port", "emulate", "--camera", "sim", "--seed", "2", "--seconds", "2.0",
                 "--dry-run", "--record", str(path)])
    out = capsys.readouterr().out
    assert code == 0 and "outcome: timeout" in out
    # the status line is the driver's after it closed, not the one of the last tick
    assert re.search(r"^link closed \| idle \| sent \d+", out, re.M), out
    # the driver's sender at real-time priority, or the one line that says why not
    assert re.search(r"^base sender: (SCHED_FIFO priority 10|normal \(SCHED_FIFO priority 10 refused: .+\))$", out, re.M)
    # dry run: the simulated robot never moved from the start (-2.1, 0)
    x, y = (float(v) for v in out.split("true_final: ")[1].split()[:2])
    assert abs(x + 2.1) < 1e-6 and abs(y) < 1e-6
    rec = read_recording(path)
    assert rec.complete and rec.config["source"] == "robot" and rec.kind == "camera"
    assert len(rec.ticks) > 20 and rec.ticks[-1]["encoders"] is not None
    # what went on the wire: stop frames only (dry run), while the planner asked to move
    wire = [t["extras"] for t in rec.ticks if "extras" in t]
    assert rec.sent and all(not s["wire"]["driving"] for s in rec.sent.values())
    assert any(abs(s["command"][0]) > 0.01 for s in rec.sent.values()) and wire


def test_robot_run_refuses_sim_camera_on_a_real_port(capsys) -> None:
    assert main(["robot", "run", "--port", "loop://", "--camera", "sim"]) == 2
    assert "--port emulate" in capsys.readouterr().err


def test_check_names_the_parameter_to_change_even_when_none_fixes_it(capsys) -> None:
    from omnilab.robot.emulator import Faults

    with Emulator(faults=Faults(stuck_encoder=1)) as em:
        code = main(["base", "check", "--port", em.port, "--spin", "0.4"])
    out = capsys.readouterr().out
    assert code == 1 and "wheel 1 (channel 1)" in out and "no motion" in out
    assert "unplugged or stuck" in out and "pwm_offset[1]" in out
    assert "no BaseParams change fixes it" in out and "BaseParams()" not in out


def _jog_suspended_by_sigstop() -> tuple[subprocess.Popen, str, list, float, int]:
    import signal

    env = dict(os.environ, PYTHONPATH=ROOT)
    with Emulator() as em:
        # a long jog: the suspension must land inside it also when a loaded machine makes the first
        # drive frame reach the emulator late (the jog ends at the suspension, not after 10 s)
        p = subprocess.Popen([sys.executable, "-m", "omnilab.cli", "base", "jog", "--port", em.port, "--vx", "0.2",
                              "--seconds", "10"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            t0 = time.monotonic()
            t_end = t0 + 30
            while not any(not r.frame.is_stop for r in em.received()) and time.monotonic() < t_end:
                time.sleep(0.02)
            waited = time.monotonic() - t0
            time.sleep(0.5)
            before = p.poll()
            p.send_signal(signal.SIGSTOP)
            t_stop = em.clock.now()
            time.sleep(1.5)
            p.send_signal(signal.SIGCONT)
            _, err = p.communicate(timeout=30)
        finally:
            p.kill()
        rx = em.received()
        late = [r for r in rx if t_stop < r.time and not r.frame.is_stop]
        why = dict(waited_s=round(waited, 2), exited_before_stop=before, frames=len(rx),
                   drive_frames=sum(not r.frame.is_stop for r in rx), stderr=err)
        return p, why, late, t_stop, em.controller.watchdog_trips


def test_a_jog_suspended_by_sigstop_says_why_it_ended_early_and_exits_1() -> None:
    # On waking, the driver's threads may see the silent link (the controller's frames stopped
    # arriving while the process stood still) before the jog's loop sees the gap: the jog must
    # still say that it stood still (it once broke out on that fault, which cleared a moment later,
    # and exited 0 saying nothing)
    p, why, late, t_stop, trips = _jog_suspended_by_sigstop()
    err = why["stderr"]
    assert p.returncode == 1 and "stood still" in err and "early" in err, (p.returncode, why)
    assert trips >= 1  # the firmware's watchdog stopped the wheels while the host stood still
    # nothing drove while it stood still (frames already on the way when the signal landed aside)
    assert not [r for r in late if t_stop + 0.1 < r.time < t_stop + 1.5], [r.time - t_stop for r in late][:5]


def test_robot_run_streams_live_to_a_served_port(capsys) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = main(["robot", "run", "--port", "emulate", "--camera", "sim", "--seed", "2", "--seconds", "2.0",
                 "--dry-run", "--no-record", "--rerun-serve", str(port), "--rerun-bind", "127.0.0.1",
                 "--rerun-image-rate", "2"])
    out = capsys.readouterr().out
    assert code == 0 and f"live stream: rerun+http://127.0.0.1:{port}/proxy" in out
    line = next(ln for ln in out.splitlines() if ln.startswith("live stream:") and "ticks sent" in ln)
    sent = int(line.split("live stream: ")[1].split()[0])
    assert sent > 0, line
    frames = int(line.split(" frames)")[0].rsplit("(", 1)[1])
    assert frames <= 2.0 * 2 + 1, line  # 2 s of run, at most 2 frames a second
