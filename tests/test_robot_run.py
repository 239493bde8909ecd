"""The avoidance run closed loop through a pty: simulated camera -> vision -> SPA -> command frames
-> emulated controller -> wheels moving the pymunk robot -> encoder frames -> odometry.

The independent answer is the simulator's own trial (omnilab.sim.trial.run_trial) on the
same layout with the same method: the robot behind the serial link must end the same way. The
emulated world runs twice as fast as real time (one shared clock) to keep the tests short.
"""

import sys

import numpy as np
import pytest

from omnilab.loop import Hook
from omnilab.robot.emulator import Faults
from omnilab.robot.run import emulated_robot, run_robot
from omnilab.runfile import LayoutSpec, RunConfig
from omnilab.sim.field import generate_layout
from omnilab.sim.trial import run_trial

CFG = RunConfig(perception="camera")  # SPA at 0.25 m/s, 20 Hz control, 15 frames/s

RATE = 2.0  # run-seconds per wall second


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 3, 5])
def test_closed_loop_through_the_pty_ends_like_the_simulator(seed) -> None:
    cfg = CFG.replace(layout=LayoutSpec(seed=seed))
    sim = run_trial(cfg)
    layout = cfg.layout.build()
    tol = cfg.trial.goal_tolerance
    with emulated_robot(layout, rate=RATE, cfg=cfg) as robot:
        res = run_robot(robot.driver, robot.camera, robot.goal_start, cfg, truth=robot.true_pose)
        world = robot.emulator.world
        truth = robot.true_pose()
        driving = sum(not r.frame.is_stop for r in robot.emulator.received())
    assert res.outcome == sim.outcome == "success", (res.outcome, sim.outcome, res.faults, truth)
    assert world.contacts == () and not world.crossed_boundary
    # arrival judged on odometry; the true pose agrees
    assert np.hypot(truth.x - layout.field.destination_x, truth.y) < tol + 0.03
    assert np.abs(res.odometry[-1, 1:3] - (res.truth[-1, 1:3] - [layout.field.start_x, 0])).max() < 0.03
    assert res.summary.frames > 100 and driving > 500  # real frames crossed the pty
    assert res.odometry[-1, 0] == pytest.approx(sim.metrics.time, rel=0.2)


class PressEstop(Hook):
    """Presses the e-stop after ``after`` ticks of driving."""

    def __init__(self, driver, after):
        self.driver, self.after = driver, after
        self.driving = 0
        self.pressed_at = None

    def step(self, step):
        self.driving += step.command.speed > 0.01
        if self.driving == self.after and self.pressed_at is None:
            self.driver.estop("test: e-stop button")
            self.pressed_at = self.driver.clock.now()


def test_estop_during_a_run_stops_it_and_the_base() -> None:
    with emulated_robot(generate_layout(2), rate=RATE) as robot:
        hook = PressEstop(robot.driver, 20)
        res = run_robot(robot.driver, robot.camera, robot.goal_start, CFG.updated(time_limit=10.0),
                        hooks=[hook])
        robot.clock.sleep(0.3)
        rx = robot.emulator.received()
        v = robot.emulator.world.velocity_world
        status = robot.driver.status()
    assert res.outcome == "e-stop" and status.estop
    assert any(not r.frame.is_stop for r in rx if r.time < hook.pressed_at)
    # frames are stamped when the emulator reads them: one written just before the press may be
    # read just after it; nothing written after the press drives
    late_drives = [r for r in rx if r.time > hook.pressed_at and not r.frame.is_stop]
    assert len(late_drives) <= 1
    assert all(r.frame.is_stop for r in rx if r.time > hook.pressed_at + 0.05)
    assert np.hypot(v[0], v[1]) < 0.01


def test_silent_controller_during_a_run_is_a_base_fault() -> None:
    with emulated_robot(generate_layout(2), rate=RATE, faults=Faults(silent_after=2.0)) as robot:
        res = run_robot(robot.driver, robot.camera, robot.goal_start, CFG.updated(time_limit=10.0))
        t_end = robot.clock.now()
        robot.clock.sleep(0.3)
        late = [r for r in robot.emulator.received() if r.time > t_end]
    assert res.outcome.startswith("base fault: controller silent")
    # the controller fell silent 2 s after it started; the driver noticed link_timeout later
    timeout = robot.driver.params.link_timeout
    t_fault = next(f.time for f in res.faults if f.kind == "silent") - robot.emulator.controller.t0
    assert 2.0 + timeout - 0.05 < t_fault < 2.0 + timeout + 0.5
    assert late and all(r.frame.is_stop for r in late)


def test_faulty_link_still_reaches_the_goal() -> None:
    """Dropped and corrupted bytes and 20 ms of latency on a layout the simulator passes: the
    parser throws the broken frames away and the run goes on."""
    faults = Faults(seed=7, drop=0.002, corrupt=0.002, garbage=0.05, latency=0.02)
    with emulated_robot(generate_layout(3), rate=RATE, faults=faults) as robot:
        res = run_robot(robot.driver, robot.camera, robot.goal_start, CFG)
        status = robot.driver.status()
        world = robot.emulator.world
    assert res.outcome == "success" and world.contacts == ()
    assert status.bad_crc > 0 and status.dropped_bytes > 0


def test_dry_run_computes_commands_but_never_moves() -> None:
    with emulated_robot(generate_layout(2), rate=RATE, dry_run=True) as robot:
        start = robot.true_pose()
        res = run_robot(robot.driver, robot.camera, robot.goal_start, CFG.updated(time_limit=2.0))
        end = robot.true_pose()
        rx = robot.emulator.received()
    assert res.outcome == "timeout"
    # the planner wanted to drive (within its acceleration window of the measured speed, 0)
    assert np.abs(res.commands[:, 1]).max() > 0.02
    assert rx and all(r.frame.is_stop for r in rx)
    assert (end.x, end.y, end.theta) == pytest.approx((start.x, start.y, start.theta), abs=1e-9)


def test_heading_for_the_goal_as_seen_corrects_a_wrong_destination() -> None:
    # the destination given in the start frame is 0.35 m off (a robot put down askew, odometry
    # that drifts): heading for the yellow goal as the camera sees it still ends at the field's
    # destination, judged by the emulated robot's true pose
    cfg = CFG.replace(layout=LayoutSpec(seed=1)).updated(("trial.destination", "goal_seen"))
    layout = cfg.layout.build()
    with emulated_robot(layout, rate=RATE, cfg=cfg) as robot:
        wrong = np.asarray(robot.goal_start) + [0.0, 0.35]
        res = run_robot(robot.driver, robot.camera, wrong, cfg, truth=robot.true_pose)
        truth = robot.true_pose()
    assert res.outcome == "success", (res.outcome, res.faults, truth)
    assert np.hypot(truth.x - layout.field.destination_x, truth.y) < cfg.trial.goal_tolerance + 0.05, truth
    # the given point itself was never reached: the camera moved the destination
    assert np.hypot(truth.x - layout.field.destination_x, truth.y - 0.35) > 0.2


class SwitchInterval(Hook):
    """Notes the interpreter's switch interval at every tick; raises at tick ``fail_at``."""

    def __init__(self, fail_at=None):
        self.seen, self.fail_at = [], fail_at

    def step(self, step):
        self.seen.append(sys.getswitchinterval())
        if len(self.seen) == self.fail_at:
            raise RuntimeError("test: a hook fails mid-run")


@pytest.mark.parametrize("fails", [False, True])
def test_a_run_shortens_the_switch_interval_and_restores_it(fails) -> None:
    before = sys.getswitchinterval()
    assert before == pytest.approx(0.005)  # Python's default, which a 50 Hz sender waits up to for the lock
    hook = SwitchInterval(fail_at=5 if fails else None)
    with emulated_robot(generate_layout(2), rate=RATE, cfg=CFG) as robot:
        try:
            run_robot(robot.driver, robot.camera, robot.goal_start, CFG.updated(time_limit=1.0), hooks=[hook])
        except RuntimeError as exc:
            assert fails and "mid-run" in str(exc)
        else:
            assert not fails
        after = sys.getswitchinterval()
        untouched = SwitchInterval()  # switch_interval=None: the interpreter keeps its own
        run_robot(robot.driver, robot.camera, robot.goal_start, CFG.updated(time_limit=0.3), hooks=[untouched],
                  switch_interval=None)
    assert len(hook.seen) >= 5 and all(x == pytest.approx(0.0005) for x in hook.seen)  # 0.5 ms while it ran
    assert after == before and sys.getswitchinterval() == before
    assert untouched.seen and all(x == pytest.approx(before) for x in untouched.seen)
