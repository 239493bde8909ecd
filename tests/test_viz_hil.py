"""The notebook's hardware-in-the-loop helpers: the run logger's recording, the widgets' actions."""

import time

from omnilab import viz
from omnilab.robot.run import emulated_robot, run_robot
from omnilab.runfile import RunConfig
from omnilab.sim.field import generate_layout
from omnilab.viz.hil import RobotRunLogger, StatusLine, estop_panel, jog_panel


def test_robot_run_is_recorded(tmp_path) -> None:
    layout = generate_layout(2)
    path = tmp_path / "run.rrd"
    rec = viz.new_recording("hil", path)
    with emulated_robot(layout, rate=2.0) as robot:
        cfg = RunConfig(perception="camera").updated(time_limit=1.5)
        res = run_robot(robot.driver, robot.camera, robot.goal_start, cfg,
                        hooks=[RobotRunLogger(rec, layout, image_every=5)], truth=robot.true_pose)
    viz.close(rec)
    assert res.outcome == "timeout" and res.summary.ticks > 5 and res.summary.frames > 0
    entities = viz.recorded_entities(path)
    for e in ("/field/robot/footprint", "/field/odometry/0", "/field/truth/0", "/camera/image", "/robot/scan",
              "/robot/robot/footprint", "/robot/robot/front",
              "/plots/wheel_speeds", "/base/status"):
        assert e in entities, sorted(entities)


def test_widgets_act_on_the_driver() -> None:
    with emulated_robot(generate_layout(2)) as robot:
        d = robot.driver
        status = StatusLine(d)
        assert "link" in status.text()
        panel = estop_panel(d)
        stop_button, reset_button, state = panel.children
        assert "released" in state.value
        stop_button.click()
        assert d.status().estop and "E-STOP" in status.text() and "LATCHED" in state.value
        assert "#c00" in status._html()  # red: the e-stop
        reset_button.click()
        assert not d.status().estop and "released" in state.value
        jog, deadman = jog_panel(d, hold=0.3)
        jog.children[0].value = 0.1  # moving the vx slider renews the dead-man
        assert deadman.active and deadman.command == (0.1, 0.0, 0.0)
        time.sleep(0.5)
        assert not deadman.active and deadman.expired_at is not None
        deadman.close()


def test_the_status_line_given_to_a_run_says_why_its_ticks_stopped() -> None:
    import numpy as np

    from omnilab.robot.base import BaseDriver
    from omnilab.robot.clock import Clock
    from omnilab.robot.emulator import Emulator
    from tests.test_robot_health import StagedCamera, good_frames

    good = good_frames(6)
    clock = Clock()
    with Emulator(clock=clock) as em, BaseDriver(em.port, clock=clock, handle_signals=False) as d:
        status = StatusLine(d)
        cam = StagedCamera(good + [np.zeros_like(good[0])] * 8, clock)
        res = run_robot(d, cam, (4.2, 0.0), RunConfig(perception="camera").updated(time_limit=3.0), hooks=[status])
        text = status.text()
    assert f"dark {res.stops['dark']}" in text and "last stop: camera lost" in text


def test_after_the_base_is_closed_the_widgets_say_so_and_which_cell_reopens_it() -> None:
    robot = emulated_robot(generate_layout(2))
    d = robot.driver
    status = StatusLine(d, every=0.05)
    status.start()
    panel = estop_panel(d, status)
    jog, deadman = jog_panel(d, hold=0.3)
    stop_button, _, state = panel.children
    note = jog.children[-1]
    robot.close()
    deadline = time.monotonic() + 10  # the status line's thread draws its last word and ends
    while "closed" not in status.widget.value and time.monotonic() < deadline:  # (0.3 s was short at load 16)
        time.sleep(0.05)
    assert "closed" in status.widget.value and "#666" in status.widget.value  # grey, not the last green
    assert "Connect" in state.value and "closed" in state.value  # the follower was told
    stop_button.click()  # does not raise, says it
    assert "the base is closed" in state.value and not d.status().estop
    jog.children[0].value = 0.1  # moving a slider on a closed base: said, not silently nothing
    assert "the base is closed" in note.value and "Connect" in note.value and not deadman.active
    deadman.close()


def test_the_status_colours_mean_one_thing_each() -> None:
    from dataclasses import replace

    from omnilab.viz.hil import base_state, colour

    with emulated_robot(generate_layout(2)) as robot:
        d = robot.driver
        time.sleep(0.3)  # encoder frames have come: the link is ok, nothing asked
        rest = d.status()
        assert not rest.driving
        # at rest: grey idle, whether or not the host watchdog holds the base (no orange WATCHDOG)
        assert base_state(rest)[0] == "idle" and base_state(replace(rest, watchdog=True))[0] == "idle"
        assert "WATCHDOG" not in StatusLine(d).text()
        assert base_state(replace(rest, driving=True))[0] == "driving"
        assert base_state(replace(rest, driving=True, link="waiting"))[0] == "warning"
        gaps = replace(rest, driving=True, encoder_gaps=rest.encoder_gaps + 2)
        assert base_state(gaps, rest)[0] == "warning"  # new gaps since the last look: a warning
        assert base_state(gaps, gaps)[0] == "driving"  # old gaps are history, not a warning now
        assert base_state(replace(rest, estop=True))[0] == "fault"
        assert base_state(replace(rest, link="silent"))[0] == "fault"
        assert base_state(replace(rest, fault="wheel 1 stuck"))[0] == "fault"
        assert base_state(replace(rest, link="closed", estop=True))[0] == "closed"
        states = ("driving", "idle", "warning", "fault")
        assert len({colour(k) for k in states}) == 4
        d.command(0.1, 0.0, 0.0)
        time.sleep(0.1)
        assert base_state(d.status())[0] == "driving"


def test_a_confirmation_stops_a_live_cell_and_never_blocks_a_headless_one(monkeypatch) -> None:
    import pytest

    from omnilab.viz.hil import Confirmation, NotConfirmed

    monkeypatch.setenv("OMNILAB_HEADLESS", "0")
    c = Confirmation("the robot is lifted")
    assert not c.given
    with pytest.raises(NotConfirmed, match="the robot is lifted"):
        c.require()
    c.box.value = True
    assert c.given and c.require() == ""
    emulated = Confirmation("the robot is lifted", ask=False)  # the notebook lifts the emulated robot itself
    assert emulated.given and emulated.require() == ""
    monkeypatch.setenv("OMNILAB_HEADLESS", "1")
    h = Confirmation("the robot is lifted")
    assert h.given and "headless" in h.require()
