"""The driver and the emulated controller through real bytes on a pseudo-terminal.

Times are the emulator's own: it stamps every frame it receives and every encoder period
on the clock it shares with the driver (or, for a driver in another process, on its own).
"""

import errno
import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from omnilab.params import ParamsError
from omnilab.robot.base import (
    BaseDriver,
    BaseParams,
    check_command,
    counts_to_wheel_speeds,
    wheel_speeds_to_pwm,
)
from omnilab.robot.clock import Clock
from omnilab.robot.emulator import ControllerParams, Emulator, Faults
from omnilab.robot.kinematics import OmniBase, body_to_wheels, counts_per_period
from omnilab.robot.protocol import EncoderFrame, FrameFormat, encode_encoder

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SLACK = 0.1  # s, allowance for thread scheduling on a loaded machine


def drive_for(d: BaseDriver, seconds: float, cmd=(0.3, 0.0, 0.0)) -> float:
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        d.command(*cmd)
        time.sleep(0.02)
    return d.clock.now()


def wait_for(pred, timeout=3.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.01)
    return False


# --- the pure conversions ------------------------------------------------------------------------
def test_pwm_by_hand() -> None:
    p = BaseParams(pwm_per_rad_s=(10.0, 20.0, 10.0), pwm_offset=(0.0, 5.0, 0.0), motor_sign=(1, -1, 1),
                   wheel_order=(2, 0, 1))
    # channel 0 drives wheel 2, channel 1 wheel 0 (sign -1), channel 2 wheel 1
    pwm, factor = wheel_speeds_to_pwm(p, np.array([4.0, -3.0, 1.0]))
    assert factor == 1.0 and pwm == (10, -(5 + 80), -30)
    # wheel 0 at 30 rad/s needs 605 counts on channel 1: everything slows by (512-5)/600
    pwm, factor = wheel_speeds_to_pwm(p, np.array([30.0, -3.0, 1.0]))
    assert factor == pytest.approx(507 / 600)
    assert pwm[1] == -512 and pwm[0] == round(10 * factor) and pwm[2] == round(-30 * factor)


def test_counts_to_speed_inverts_the_encoder() -> None:
    p = BaseParams(encoder_order=(1, 2, 0), encoder_sign=(-1, 1, 1))
    w = np.array([3.0, -7.0, 11.0])
    per_channel = counts_per_period(p.base, w[[1, 2, 0]], p.encoder_period) * np.array([-1, 1, 1])
    assert counts_to_wheel_speeds(p, per_channel) == pytest.approx(w)


@pytest.mark.parametrize("cmd", [(math.nan, 0, 0), (0, math.inf, 0), (1.2, 0, 0), (0.8, 0.8, 0), (0, 0, -5)])
def test_bad_commands_are_refused(cmd) -> None:
    out, why = check_command(BaseParams(), cmd)
    assert out is None and why


# --- through the pty -----------------------------------------------------------------------------
@pytest.fixture
def link():
    clock = Clock()
    em = Emulator(clock=clock)
    port = em.start()
    drivers = []

    def driver(**kw):
        d = BaseDriver(port, clock=clock, handle_signals=False, **kw)
        drivers.append(d)
        return d

    yield em, driver
    for d in drivers:
        d.close()
    em.stop()


def test_a_command_stops_at_its_own_deadline_before_the_watchdog(link) -> None:
    # The run loop's command is good only while its frame is young enough (capture + max_age):
    # a loop that then stalls must not drive on for the watchdog's whole command_timeout.
    em, driver = link
    d = driver()
    drive_for(d, 0.3)
    t_cmd = d.clock.now()
    d.command(0.3, 0.0, 0.0, valid_until=t_cmd + 0.15)  # the last command, then the loop stalls
    assert wait_for(lambda: d.status().watchdog, 2.0)
    time.sleep(0.05)
    rx = em.received()
    assert any(not r.frame.is_stop for r in rx if r.time > t_cmd)  # it drove until the deadline
    first_stop = next(r.time for r in rx if r.time > t_cmd and r.frame.is_stop)
    assert 0.15 - 0.02 < first_stop - t_cmd <= 0.15 + d.params.send_period + SLACK
    assert first_stop - t_cmd < d.params.command_timeout  # not the watchdog's stop
    assert all(r.frame.is_stop for r in rx if r.time >= first_stop)
    drive_for(d, 0.2)  # a fresh command (no deadline) drives again
    assert not em.received()[-1].frame.is_stop


def test_driving_reaches_the_emulators_wheels(link) -> None:
    em, driver = link
    d = driver()
    drive_for(d, 0.6, (0.3, 0.1, 0.5))
    want = body_to_wheels(OmniBase(), np.array([0.3, 0.1, 0.5]))
    # PWM quantisation: one count is 25/492 rad/s
    assert em.wheel_speeds() == pytest.approx(want, abs=0.06)
    s = d.status()
    assert s.link == "ok" and s.fault is None and s.frames_received > 20
    assert s.velocity == pytest.approx([0.3, 0.1, 0.5], abs=0.02)


def test_host_watchdog_stops_within_timeout_plus_one_period(link) -> None:
    em, driver = link
    d = driver()
    t_cmd = drive_for(d, 0.4)  # then the loop "stalls": no more commands
    assert wait_for(lambda: d.status().watchdog, 2.0)
    time.sleep(0.1)
    rx = em.received()
    drives = [r for r in rx if not r.frame.is_stop]
    assert drives and drives[0].time < t_cmd
    first_stop = next(r.time for r in rx if r.time > t_cmd and r.frame.is_stop)
    p = d.params
    # nothing stopped early, and the stop came within command_timeout + one send period
    assert first_stop - t_cmd > p.command_timeout - 0.02
    assert first_stop - t_cmd <= p.command_timeout + p.send_period + SLACK
    assert all(r.frame.is_stop for r in rx if r.time >= first_stop)
    after = [s for s in em.samples() if s.time > first_stop + 0.011]
    assert after and not any(s.enabled for s in after) and all(t == 0 for s in after for t in s.target)
    # a fresh command drives again
    drive_for(d, 0.2)
    assert not em.received()[-1].frame.is_stop


def test_estop_latches_through_new_commands(link) -> None:
    em, driver = link
    d = driver()
    drive_for(d, 0.3)
    d.estop()
    t_e = d.clock.now()
    accepted = []
    t_end = time.monotonic() + 0.4
    while time.monotonic() < t_end:
        accepted.append(d.command(0.3, 0, 0))
        time.sleep(0.02)
    assert all(accepted)  # the commands are valid; the e-stop holds anyway
    after = [r for r in em.received() if r.time > t_e + 0.025]  # the frame in flight may still drive
    assert len(after) >= 5 and all(r.frame.is_stop and not any(r.frame.enable) for r in after)
    s = d.status()
    assert s.estop and "e-stop" in s.fault and not s.ok
    d.reset()
    time.sleep(0.1)
    assert em.received()[-1].frame.is_stop  # reset alone does not drive
    drive_for(d, 0.2)
    assert wait_for(lambda: not em.received()[-1].frame.is_stop) and d.status().ok


def test_nan_and_over_limit_commands_never_reach_the_wire(link) -> None:
    em, driver = link
    d = driver()
    drive_for(d, 0.2)
    for bad in [(math.nan, 0, 0), (0, 0, math.inf), (5.0, 0, 0)]:
        assert d.command(*bad) is False
        t_bad = d.clock.now()
        time.sleep(0.08)
        after = [r for r in em.received() if r.time > t_bad + 0.025]  # the frame in flight may still drive
        assert after and all(r.frame.is_stop for r in after)
        drive_for(d, 0.1)
    faults = [f for f in d.status().faults if f.kind == "command"]
    assert len(faults) == 3 and "not finite" in faults[0].message and "beyond max_speed" in faults[2].message
    limit = FrameFormat().command_limit
    assert all(abs(p) <= limit for r in em.received() for p in r.frame.pwm)


def test_odometry_matches_the_emulators_wheels(link) -> None:
    em, driver = link
    d = driver()
    d.reset_odometry()
    t0 = d.clock.now()
    drive_for(d, 0.8, (0.25, -0.1, 0.6))
    d.stop()
    time.sleep(0.4)
    # the emulator's own record: integrate its wheel speeds through the forward kinematics
    from omnilab.robot.kinematics import fk_matrix

    fk = fk_matrix(OmniBase())
    x = y = th = 0.0
    prev = None
    for s in em.samples():
        if s.time < t0 - 0.05:
            continue
        if prev is not None:
            dt = s.time - prev.time
            v = fk @ (0.5 * (np.array(s.wheel_speed) + np.array(prev.wheel_speed)))
            tm = th + 0.5 * v[2] * dt
            x += (math.cos(tm) * v[0] - math.sin(tm) * v[1]) * dt
            y += (math.sin(tm) * v[0] + math.cos(tm) * v[1]) * dt
            th += v[2] * dt
        prev = s
    pose = d.status().pose
    assert (pose.x, pose.y, pose.theta) == pytest.approx((x, y, th), abs=0.01)
    assert x > 0.15


def test_fuzzed_bytes_from_the_emulator_never_crash_the_driver() -> None:
    clock = Clock()
    faults = Faults(seed=3, garbage=0.5, corrupt=0.01, drop=0.01)
    with Emulator(faults=faults, clock=clock) as em:
        with BaseDriver(em.port, clock=clock, handle_signals=False) as d:
            drive_for(d, 1.0)
            s = d.status()
            assert s.link in ("ok", "silent") and not [f for f in s.faults if f.kind in ("lost", "thread")]
            assert s.frames_received > 30 and s.bad_crc > 0 and s.dropped_bytes > 0
            assert all(t.is_alive() for t in d._threads)


def test_random_bytes_on_the_pty_never_crash_the_driver() -> None:
    master, slave = os.openpty()
    import tty

    tty.setraw(slave)
    rng = np.random.default_rng(5)
    d = BaseDriver(os.ttyname(slave), handle_signals=False)
    try:
        good = encode_encoder(FrameFormat(), EncoderFrame((10, 20, 30)))
        for i in range(60):
            chunk = rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8).tobytes()
            if i % 10 == 0:
                chunk += b"\xf7\x01" + good  # headers everywhere, and some real frames
            os.write(master, chunk)
            time.sleep(0.005)
        time.sleep(0.1)
        s = d.status()
        assert s.frames_received >= 6 and s.dropped_bytes > 1000
        assert not [f for f in s.faults if f.kind in ("lost", "thread")]
        assert all(t.is_alive() for t in d._threads)
    finally:
        d.close()
        os.close(master)
        os.close(slave)


def test_silent_controller_is_a_fault_with_stop_frames() -> None:
    clock = Clock()
    with Emulator(faults=Faults(silent_after=0.3), clock=clock) as em:
        with BaseDriver(em.port, clock=clock, handle_signals=False) as d:
            drive_for(d, 1.0)
            s = d.status()
            assert s.link == "silent" and "controller silent" in s.fault and not s.ok
            t_silent = next(f.time for f in s.faults if f.kind == "silent")
            assert 0.3 + 0.5 - 0.05 < t_silent - em.controller.t0 < 0.3 + 0.5 + SLACK + 0.1
            assert all(r.frame.is_stop for r in em.received() if r.time > t_silent + 0.025)


def test_lost_port_is_a_fault_visible_to_the_caller() -> None:
    clock = Clock()
    with Emulator(faults=Faults(disconnect_after=0.3), clock=clock) as em:
        d = BaseDriver(em.port, clock=clock, handle_signals=False)
        drive_for(d, 0.8)
        s = d.status()
        assert s.link == "lost" and "lost" in s.fault and em.port in s.fault
        assert d.command(0.1, 0, 0) in (True, False)  # no exception in the caller
        d.close()


def test_bad_port_has_a_clear_message() -> None:
    from omnilab.robot.base import BaseError

    with pytest.raises(BaseError, match="/dev/does-not-exist"):
        BaseDriver("/dev/does-not-exist", handle_signals=False)


def test_loop_url_runs_without_a_controller() -> None:
    with BaseDriver("loop://", handle_signals=False) as d:
        drive_for(d, 0.2)
        s = d.status()
        assert s.frames_sent >= 5 and s.frames_received == 0


# --- across processes: a driver in a child process ----------------------------------------------
CHILD = textwrap.dedent("""
    import sys, time, os
    from omnilab.robot.base import BaseDriver
    port, mode = sys.argv[1], sys.argv[2]
    d = BaseDriver(port)
    if mode == "with":
        d.close(); d = BaseDriver(port)
        with d:
            t = time.monotonic()
            while time.monotonic() - t < 0.5:
                d.command(0.3, 0, 0); time.sleep(0.02)
        sys.exit(0)
    if mode == "raise":
        with d:
            t = time.monotonic()
            while time.monotonic() - t < 0.5:
                d.command(0.3, 0, 0); time.sleep(0.02)
            raise RuntimeError("the loop failed")
    if mode == "atexit":
        t = time.monotonic()
        while time.monotonic() - t < 0.5:
            d.command(0.3, 0, 0); time.sleep(0.02)
        sys.exit(0)   # no close(): atexit must stop the base
    print("driving", flush=True)
    while True:       # "sigint", "sigterm", "kill": driven until the signal comes
        d.command(0.3, 0, 0); time.sleep(0.02)
""")


def spawn_driver(port: str, mode: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.Popen([sys.executable, "-c", CHILD, port, mode], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def drove(em) -> bool:
    return sum(not r.frame.is_stop for r in em.received()) >= 10


@pytest.mark.parametrize("mode", ["with", "raise", "atexit", "sigint", "sigterm"])
def test_every_exit_path_sends_stop(mode) -> None:
    with Emulator() as em:
        child = spawn_driver(em.port, mode)
        try:
            assert wait_for(lambda: drove(em), 15.0), child.stderr.read() if child.poll() is not None else "no frames"
            if mode in ("sigint", "sigterm"):
                child.send_signal(signal.SIGINT if mode == "sigint" else signal.SIGTERM)
            child.wait(timeout=10)
        finally:
            child.kill()
        time.sleep(0.05)
        rx = em.received()
        last_drive = max(i for i, r in enumerate(rx) if not r.frame.is_stop)
        tail = rx[last_drive + 1:]
        assert len(tail) >= 3 and all(r.frame.is_stop for r in tail), f"{mode}: no stop frames at the end"
        # the stop frames came at once, not from the controller's watchdog 0.5 s later
        assert tail[0].time - rx[last_drive].time < 0.25
        assert not em.events(), em.events()  # the firmware watchdog had nothing to do
        if mode == "sigterm":
            assert child.returncode == 128 + signal.SIGTERM
        if mode == "raise":
            assert "the loop failed" in child.stderr.read()


@pytest.mark.parametrize("firmware_watchdog", [True, False])
def test_killed_driver_firmware_watchdog(firmware_watchdog) -> None:
    params = ControllerParams(firmware_watchdog=firmware_watchdog)
    with Emulator(params=params) as em:
        child = spawn_driver(em.port, "kill")
        try:
            assert wait_for(lambda: drove(em), 15.0)
            time.sleep(0.2)
            child.kill()  # SIGKILL: no handler runs, no stop frame is sent
            child.wait(timeout=5)
        finally:
            child.kill()
        time.sleep(0.8)
        rx = em.received()
        assert not rx[-1].frame.is_stop  # the driver died mid-drive
        t_last = rx[-1].time
        samples = em.samples()
        late = [s for s in samples if s.time > t_last + params.watchdog_timeout + params.encoder_period]
        if firmware_watchdog:
            (t_trip, what), = em.events()
            assert "watchdog" in what and t_trip - t_last == pytest.approx(params.watchdog_timeout)
            assert late and not any(s.enabled for s in late)
            # the wheels were commanded to zero within 0.5 s; the motor lag (tau 0.05 s) then
            # brings them down: after 5 tau less than 1 % of the speed is left
            before = max(abs(w) for w in samples[-1 - len(late)].wheel_speed)
            tail = [s for s in late if s.time > t_last + 0.5 + 5 * params.motor_tau]
            assert tail and max(abs(w) for w in tail[0].wheel_speed) < 0.01 * before + 1e-9
        else:
            assert late and all(s.enabled for s in late)  # the team's firmware drove on
            assert min(abs(late[-1].wheel_speed[0]), abs(late[-1].wheel_speed[1])) > 1.0


def test_a_failure_in_a_thread_becomes_a_fault_and_stop_frames() -> None:
    calls = []

    def broken_imu() -> float:
        calls.append(1)
        if len(calls) > 20:
            raise RuntimeError("IMU unplugged")
        return 0.0

    clock = Clock()
    with Emulator(clock=clock) as em, BaseDriver(em.port, clock=clock, imu=broken_imu,
                                                 handle_signals=False) as d:
        drive_for(d, 0.6)
        s = d.status()
        assert s.link == "fault" and "reader thread failed: RuntimeError: IMU unplugged" in s.fault
        t_fault = s.faults[-1].time
        time.sleep(0.1)
        after = [r for r in em.received() if r.time > t_fault + 0.025]
        assert len(after) >= 3 and all(r.frame.is_stop for r in after)


def test_tcp_link_and_its_disconnect() -> None:
    clock = Clock()
    with Emulator(link="tcp", clock=clock, faults=Faults(disconnect_after=0.8)) as em:
        assert em.port.startswith("socket://127.0.0.1:")
        with BaseDriver(em.port, clock=clock, handle_signals=False) as d:
            drive_for(d, 0.5, (0.0, 0.0, 1.0))
            assert em.wheel_speeds() == pytest.approx(body_to_wheels(OmniBase(), np.array([0, 0, 1.0])), abs=0.06)
            assert d.status().link == "ok"
            drive_for(d, 0.8, (0.0, 0.0, 1.0))
            s = d.status()
            assert s.link in ("lost", "silent") and s.fault  # the controller went away
            assert "disconnect" in [e for _, e in em.events()]


def test_imu_yaw_gives_the_odometry_heading() -> None:
    clock = Clock()
    with Emulator(clock=clock) as em, BaseDriver(em.port, clock=clock, imu=lambda: math.pi / 2,
                                                 handle_signals=False) as d:
        d.reset_odometry()
        drive_for(d, 0.6, (0.2, 0.0, 0.0))  # forward in the robot frame, which the IMU says faces +y
        p = d.status().pose
        assert p.theta == pytest.approx(math.pi / 2) and d.status().imu_yaw == pytest.approx(math.pi / 2)
        assert p.y > 0.05 and abs(p.x) < 0.01 * p.y + 1e-3


def _first_drive_time(em) -> float:
    return next(r.time for r in em.received() if not r.frame.is_stop)


def test_a_stuck_encoder_stops_the_base_within_half_a_second_with_its_reason() -> None:
    clock = Clock()
    with Emulator(clock=clock, faults=Faults(stuck_encoder=1)) as em, \
            BaseDriver(em.port, clock=clock, handle_signals=False) as d:
        drive_for(d, 0.8, (0.0, 0.0, 1.0))  # every wheel should turn for a spin on the spot
        s = d.status()
        stuck = [f for f in s.faults if f.kind == "stuck"]
        assert stuck and "wheel 1 does not turn" in stuck[0].message and s.fault == stuck[0].message
        rx = em.received()
        t0 = next(r.time for r in rx if not r.frame.is_stop)
        last_drive = max(r.time for r in rx if not r.frame.is_stop)
        assert last_drive - t0 <= 0.5  # the first drive frame to the last: the fault's detection time
        assert not s.driving and all(r.frame.is_stop for r in rx if r.time > last_drive)
        assert d.command(0.0, 0.0, 1.0) and wait_for(lambda: d.status().frames_sent > s.frames_sent + 5)
        assert not d.status().driving  # latched: a new command does not drive ...
        d.reset()  # ... until reset()
        drive_for(d, 0.1, (0.0, 0.0, 1.0))
        assert d.status().driving


def test_an_encoder_counting_the_wrong_way_is_a_wheel_fault() -> None:
    clock = Clock()
    with Emulator(ControllerParams(encoder_sign=(1, 1, -1)), clock=clock) as em, \
            BaseDriver(em.port, clock=clock, handle_signals=False) as d:
        drive_for(d, 0.8, (0.0, 0.0, 1.0))
        s = d.status()
        assert s.fault and "wheel 2 turns the wrong way" in s.fault and "encoder_sign" in s.fault
        assert max(r.time for r in em.received() if not r.frame.is_stop) - _first_drive_time(em) <= 0.5


def test_healthy_wheels_raise_no_wheel_fault_from_start_to_stop() -> None:
    clock = Clock()
    with Emulator(clock=clock) as em, BaseDriver(em.port, clock=clock, handle_signals=False) as d:
        for cmd in ((0.3, 0.0, 0.0), (0.0, -0.3, 0.0), (0.0, 0.0, 2.0), (0.0, 0.0, 0.0), (0.2, 0.2, -1.0)):
            drive_for(d, 0.4, cmd)
        s = d.status()
        assert s.fault is None and not [f for f in s.faults if f.kind in ("stuck", "gap")]
        assert em.controller.watchdog_trips == 0


def _true_travel(em, fk) -> np.ndarray:
    """(vx, vy, omega) integrated from the emulator's own wheel angles (identity wiring): where the
    wheels went, straight-line driving."""
    return fk @ np.asarray(em.controller.angle)


@pytest.mark.parametrize("drop", [0.05])
def test_dropped_encoder_frames_are_estimated_and_the_odometry_keeps_the_distance(drop) -> None:
    from omnilab.robot.kinematics import fk_matrix

    clock = Clock()
    with Emulator(clock=clock, faults=Faults(seed=5, drop_frames=drop)) as em, \
            BaseDriver(em.port, clock=clock, handle_signals=False) as d:
        d.reset_odometry()
        with em.lock:
            a0 = np.asarray(em.controller.angle).copy()
        drive_for(d, 2.0, (0.4, 0.0, 0.0))
        d.stop()
        time.sleep(0.4)
        s = d.status()
        with em.lock:
            wheels = fk_matrix(d.params.base) @ (np.asarray(em.controller.angle) - a0)
            made = em.controller.sent_frames
    lost = made - s.frames_received
    assert lost > 0.03 * made  # about 5 % of the frames were lost on the way
    assert s.encoder_estimated == pytest.approx(lost, abs=3) and s.encoder_gaps > 0
    assert s.fault is None
    assert wheels[0] > 0.5
    assert abs(s.pose.x - wheels[0]) <= 0.02 * wheels[0]  # 2 % of the wheels' distance


def test_a_reader_that_sees_the_driver_closed_never_reads_its_link_ok(link) -> None:
    # close() joins its threads and sends stop frames before it is done: a reader (the notebook's
    # status line) that sees ``closed`` at the start of that must already read "closed", not "ok"
    import threading

    em, driver = link
    d = driver()
    drive_for(d, 0.3)
    assert d.status().link == "ok"
    seen: list[tuple[str, bool]] = []

    def watch() -> None:
        while not d.closed:
            pass
        s = d.status()
        seen.append((s.link, s.driving))

    t = threading.Thread(target=watch)
    t.start()
    d.close()
    t.join(5)
    assert seen == [("closed", False)]


def _fifo_allowed() -> bool:
    """Can a thread of this process take SCHED_FIFO (root, CAP_SYS_NICE or an rtprio limit)?"""
    result = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            result.append(True)
        except (AttributeError, OSError):
            result.append(False)

    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return result[0]


@pytest.mark.parametrize("case", ["realtime", "refused", "off"])
def test_the_sender_runs_at_real_time_priority_or_says_why_not_and_drives_anyway(link, monkeypatch, case) -> None:
    em, driver = link
    if case == "realtime" and not _fifo_allowed():
        pytest.skip("this process may not use SCHED_FIFO")
    if case == "refused":  # a robot computer without the right: the kernel answers EPERM
        def refuse(*args):
            raise PermissionError(errno.EPERM, os.strerror(errno.EPERM))
        monkeypatch.setattr(os, "sched_setscheduler", refuse)
    d = driver(params=BaseParams(realtime_priority=0 if case == "off" else 10))
    drive_for(d, 0.4)
    assert drove(em)  # real command frames crossed the pty whatever the scheduling
    sender = next(t for t in d._threads if t.name == "omnilab-base-sender")
    # the kernel's view of that one thread (not of the process: the main thread stays normal)
    policy, prio = os.sched_getscheduler(sender.native_id), os.sched_getparam(sender.native_id).sched_priority
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    if case == "realtime":
        assert (policy, prio) == (os.SCHED_FIFO, 10) and d.scheduling == "SCHED_FIFO priority 10"
    else:
        assert policy == os.SCHED_OTHER and d.scheduling.startswith("normal")
        assert ("refused: Operation not permitted" in d.scheduling) == (case == "refused")
        assert ("realtime_priority 0" in d.scheduling) == (case == "off")


@pytest.mark.parametrize("bad", [-1, 100, 2.5, True])
def test_realtime_priority_out_of_range_is_refused(bad) -> None:
    with pytest.raises(ParamsError, match="realtime_priority"):
        BaseParams(realtime_priority=bad)
