"""The run loop on a scripted source: what it plans on, what the sink and hooks get, how it ends."""

import numpy as np
import pytest

from omnilab.loop import Frame, Hook, NullSink, Tick, run_loop
from omnilab.pipeline import Pipeline
from omnilab.planning.base import STOP, VelocityLimits
from omnilab.planning.baselines import GoStraight
from omnilab.scan import Scan


class Script:
    """A source that hands out ``frames[k]`` (or None) at tick k, then ends."""

    outcome = None

    def __init__(self, frames):
        self.frames = frames
        self.k = 0

    def next(self):
        if self.k == len(self.frames):
            self.outcome = "end of script"
            return None
        t = Tick(self.k, 0.1 * self.k, self.frames[self.k], np.array([2.0, 0.0]), np.zeros(3), 0.1)
        self.k += 1
        return t


class Sink:
    outcome = None

    def __init__(self, stop_after=None):
        self.commands = []
        self.stop_after = stop_after

    def apply(self, command, tick):
        self.commands.append(command)
        if self.stop_after is not None and len(self.commands) == self.stop_after:
            self.outcome = "sink said so"
            return True
        return False


class Seen(Hook):
    def __init__(self):
        self.calls = []

    def start(self, info):
        self.calls.append(("start", info.source))

    def step(self, step):
        self.calls.append(("step", step.tick.index, step.new_frame, None if step.result is None else step.result.scan))

    def end(self, summary):
        self.calls.append(("end", summary.outcome, summary.ticks, summary.frames))


def scan(r: float) -> Scan:
    return Scan.from_ranges(np.full(8, r))


def test_stop_before_the_first_frame_then_replan_on_the_last_scan():
    a, b = Frame(scan(1.0), 0, 0.0, 0.0), Frame(scan(2.0), 1, 0.2, 0.2)
    source, sink, hook = Script([None, a, a, b]), Sink(), Seen()
    summary = run_loop(source, Pipeline(GoStraight(limits=VelocityLimits(max_speed=0.5))), sink, [hook])
    assert sink.commands[0] == STOP
    assert all(c.vx == pytest.approx(0.5) for c in sink.commands[1:])
    steps = [c for c in hook.calls if c[0] == "step"]
    assert [s[2] for s in steps] == [False, True, False, True]  # frame a is new once, b once
    assert steps[2][3] is steps[1][3]  # tick 2 re-plans on tick 1's scan
    assert hook.calls[0] == ("start", "Script") and hook.calls[-1] == ("end", "end of script", 4, 2)
    assert (summary.outcome, summary.ticks, summary.frames) == ("end of script", 4, 2)


def test_the_sink_ends_the_run_and_its_word_wins():
    f = Frame(scan(1.0), 0, 0.0, 0.0)
    sink = Sink(stop_after=2)
    summary = run_loop(Script([f] * 5), Pipeline(GoStraight()), sink)
    assert len(sink.commands) == 2 and summary.outcome == "sink said so"
    assert run_loop(Script([f]), Pipeline(GoStraight()), NullSink()).outcome == "end of script"


def test_the_sink_gets_each_command_before_any_hook_sees_its_tick_and_hooks_see_the_last_tick():
    """A hook (a Rerun logger compressing an image) never delays the command: the sink is told first."""
    events = []

    class Ordered(Sink):
        def apply(self, command, tick):
            events.append(("sink", tick.index))
            return super().apply(command, tick)

    class Logger(Hook):
        def step(self, step):
            events.append(("hook", step.tick.index))

    f = Frame(scan(1.0), 0, 0.0, 0.0)
    summary = run_loop(Script([f] * 5), Pipeline(GoStraight()), Ordered(stop_after=3), [Logger(), Logger()])
    assert events == [("sink", 0), ("hook", 0), ("hook", 0), ("sink", 1), ("hook", 1), ("hook", 1),
                      ("sink", 2), ("hook", 2), ("hook", 2)]
    assert summary.ticks == 3 and summary.outcome == "sink said so"


def test_hooks_see_the_end_when_the_planner_raises():
    class Broken:
        name, limits = "broken", VelocityLimits()

        def reset(self):
            pass

        def step(self, *args):
            raise RuntimeError("planner bug")

    hook = Seen()
    with pytest.raises(RuntimeError, match="planner bug"):
        run_loop(Script([Frame(scan(1.0), 0, 0.0, 0.0)]), Pipeline(Broken()), Sink(), [hook])
    assert hook.calls[-1] == ("end", "interrupted", 0, 0)


def test_a_camera_that_stalls_stops_the_robot_once_its_last_frame_is_too_old():
    # One frame at t = 0, then nothing new: the loop re-plans on it until it is older than the
    # frame-health budget (HealthParams.max_age, 0.5 s), then stops; a fresh frame drives again.
    a, b = Frame(scan(2.0), 0, 0.0, 0.0), Frame(scan(2.0), 1, 0.9, 0.9)
    sink = Sink()
    run_loop(Script([a] * 9 + [b]), Pipeline(GoStraight(limits=VelocityLimits(max_speed=0.5))), sink)
    moving = [c.vx > 0 for c in sink.commands]
    assert moving == [True] * 6 + [False] * 3 + [True]  # ticks at 0.0 ... 0.5 s drive, 0.6-0.8 s stop


class Judged:
    """A stand-in vision stage: a frame's first pixel 0 means unusable ("frame too dark ...")."""

    params = None

    def process(self, image, time=0.0):
        from types import SimpleNamespace

        ok = bool(image[0, 0, 0])
        return SimpleNamespace(ok=ok, problem="" if ok else "frame too dark: test frame", scan=scan(2.0))


def _image(v: int, k: int) -> np.ndarray:
    a = np.full((8, 8, 3), v, np.uint8)
    a[4, 4, 1] = k  # frames differ, so none is frozen
    return a


@pytest.mark.parametrize("carry", [True, False])
def test_ticks_re_planning_on_a_bad_frame_carry_its_verdict_and_age(carry):
    # 20 Hz ticks, a frame every third tick: good, bad, good. The bad frame's own tick stops
    # either way; its re-planning ticks stop too when the verdict is carried, and drive on its
    # scan as old runs did when it is not.
    from omnilab.vision.health import HealthParams

    images = [_image(100, 0), _image(0, 1), _image(100, 2)]
    frames = [Frame(images[k // 3], k // 3, 0.1 * (k - k % 3), 0.1 * (k - k % 3)) for k in range(9)]
    seen = []

    class Ages(Hook):
        def step(self, step):
            seen.append((step.result.frame_index, round(step.result.age, 9), step.result.stop, step.new_frame))

    sink = Sink()
    pipe = Pipeline(GoStraight(limits=VelocityLimits(max_speed=0.5)), Judged(), HealthParams(carry_verdict=carry))
    summary = run_loop(Script(frames), pipe, sink, [Ages()])
    moving = [c.vx > 0 for c in sink.commands]
    bad = [False, not carry, not carry]
    assert moving == [True] * 3 + [False] + bad[1:] + [True] * 3
    assert [s[0] for s in seen] == [0, 0, 0, 1, 1, 1, 2, 2, 2] and summary.frames == 3
    assert [s[1] for s in seen] == [0.0, 0.1, 0.2] * 3  # the age grows on the re-planning ticks
    assert [s[3] for s in seen] == [True, False, False] * 3
    assert seen[3][2] == "dark" and seen[4][2] == ("dark" if carry else "")


def test_a_tick_the_source_holds_stops_with_the_sources_reason():
    class Held(Script):
        def next(self):
            t = super().next()
            if t is not None and t.index == 1:
                t = Tick(t.index, t.time, t.frame, t.goal_robot, t.velocity_robot, t.period,
                         hold="controller silent: test", hold_kind="controller silent")
            return t

    stops = []

    class Stops(Hook):
        def step(self, step):
            stops.append(step.result.stop)

    sink = Sink()
    run_loop(Held([Frame(scan(2.0), 0, 0.0, 0.0)] * 3), Pipeline(GoStraight(limits=VelocityLimits(max_speed=0.5))),
             sink, [Stops()])
    assert [c.vx > 0 for c in sink.commands] == [True, False, True]
    assert stops == ["", "controller silent", ""]
