"""The one run loop: a frame source, the :class:`~omnilab.pipeline.Pipeline`, a command sink, hooks.

Every run of omnilab (a simulator trial, the replay of a recorded run, the real robot) is this
loop with a different (source, sink) pair; the loop never knows which::

    tick = source.next()              -> Tick (time, newest usable Frame, goal, velocity) | None
    result = pipeline.step(frame ...) -> PipelineResult                     (pure, per frame)
    sink.apply(command, tick)         -> True when the run is over   sim world | base | nothing
    for hook in hooks: hook.step(Step)                   viz logger, recorder, metrics, progress

========================  ==============================  ==================================
pair                      source                          sink
========================  ==============================  ==================================
simulator                 ``omnilab.sim.trial``           the same object (steps the world)
replay                    a recorded run                  :class:`NullSink` (open loop)
robot                     camera + base odometry          the base driver
========================  ==============================  ==================================

Frame health is a property of the tick (:meth:`omnilab.pipeline.Pipeline.tick`): every tick
knows the frame it used, that frame's verdict (:mod:`omnilab.vision.health`: too dark, washed
out, uniform, frozen) and its age, and no tick drives without a healthy frame younger than
``max_age``. A tick without a new frame re-plans on the last frame's scan (the planner runs at the
control rate, vision once per frame) and carries that frame's verdict and its growing age, so a
stalled camera stops the robot ``max_age`` after its last frame. Before the first usable frame the
command is a stop. One clock: a source gives its ticks' times and its frames' capture and usable
times on the same clock, so a frame's age is ``tick.time - frame.capture_time`` and nothing else.
A source may also tell a tick to hold (``Tick.hold``: an e-stop, a base fault): the pipeline
then stops with that reason. ``PipelineResult.stop`` names the kind of every stop. Rerun logging
and recording are hooks the caller attaches; nothing below this module imports either. The
command goes to the sink before the hooks see the tick: a hook that logs an image to Rerun never
delays what the base is told (the tick's ``extras`` already hold what was on the wire before it).
"""

from __future__ import annotations

import time as _time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from omnilab.geometry import Pose2
from omnilab.pipeline import Pipeline, PipelineResult
from omnilab.planning.base import STOP, Command
from omnilab.scan import Scan


@dataclass(frozen=True, eq=False, slots=True)
class Frame:
    """One frame of a source: an image or an already measured scan, with its times."""

    data: Scan | NDArray[np.uint8]  # a Scan, or a (H, W, 3) uint8 BGR camera image
    index: int  # the source's frame counter (the heartbeat: it must advance)
    capture_time: float  # s, on the source's clock (that of Tick.time), when the frame was taken
    usable_time: float  # s, on the same clock, when the pipeline may use it (capture + latency)


@dataclass(frozen=True, eq=False, slots=True)
class Tick:
    """What a source hands the loop once per control period.

    ``goal_robot`` and ``velocity_robot`` are what the robot *believes* (odometry on the robot,
    the recorded values in a replay); ``truth`` is a source's ground truth (the simulator's true
    pose) for hooks and metrics only: the pipeline never sees it. ``extras`` carries whatever else
    a source measured this tick (wheel encoder counts, IMU yaw) for hooks such as the recorder.
    """

    index: int  # control tick counter
    time: float  # s, the source's clock at this tick: the clock of its frames' capture times
    frame: Frame | None  # the newest usable frame; None while there is none yet
    goal_robot: NDArray[np.float64]  # (2,) m, the goal in the robot frame
    velocity_robot: NDArray[np.float64]  # (3,) (vx m/s, vy m/s, omega rad/s), robot frame
    period: float  # s, the control period this tick plans for
    pose: Pose2 | None = None  # believed world pose, when the source knows one
    truth: Any = None  # the source's ground truth (sim: the true Pose2); never seen by the pipeline
    extras: Mapping[str, Any] = field(default_factory=dict)  # e.g. {"encoders": ..., "imu_yaw": ...}
    hold: str = ""  # why the robot must not drive this tick, as the source knows it (a base fault); "" = nothing
    hold_kind: str = ""  # the short kind of ``hold`` ("e-stop", "controller silent", "wheel stuck", ...)


@dataclass(frozen=True, eq=False, slots=True)
class Step:
    """One control tick as the hooks see it."""

    tick: Tick
    result: PipelineResult | None  # None while no frame is usable yet
    command: Command  # what was handed to the sink
    new_frame: bool  # the pipeline saw this tick's frame for the first time (vision ran)


@dataclass(frozen=True)
class RunInfo:
    """What a run is, handed to every hook before the first tick (recorders write it first)."""

    source: str  # "sim", "replay", "robot", ...
    config: Mapping[str, Any] = field(default_factory=dict)  # the effective run configuration (plain data)
    config_hash: str = ""  # a short hash of ``config``
    layout: Any = None  # omnilab.sim.field.Layout of a simulator run
    calibration: Any = None  # omnilab.camera.model.Calibration the vision stage uses, if any
    method: str = ""  # the planner's name


@dataclass(frozen=True)
class RunSummary:
    """How a run ended."""

    outcome: str  # the sink's or the source's word ("success", "contact", "end of recording", ...)
    ticks: int  # control ticks run
    frames: int  # distinct frames the pipeline saw
    wall_time: float  # s


@runtime_checkable
class Source(Protocol):
    """Yields one :class:`Tick` per control period; None when the run is over."""

    outcome: str | None  # why the run ended, when the source ended it

    def next(self) -> Tick | None: ...


@runtime_checkable
class Sink(Protocol):
    """Takes the command of each tick; returns True when the run is over."""

    outcome: str | None  # why the run ended, when the sink ended it

    def apply(self, command: Command, tick: Tick) -> bool: ...


class Hook:
    """A per-tick observer of a run (a logger, a recorder, a progress bar). Override any of these."""

    def start(self, info: RunInfo) -> None:
        """Before the first tick."""

    def step(self, step: Step) -> None:
        """After the pipeline, before the sink applies the command."""

    def end(self, summary: RunSummary) -> None:
        """After the last tick, also when the run stopped on an exception."""


class NullSink:
    """A sink that drives nothing (a replay is open loop: the motion comes from the recording)."""

    outcome: str | None = None

    def apply(self, command: Command, tick: Tick) -> bool:
        return False


def run_loop(source: Source, pipeline: Pipeline, sink: Sink, hooks: Sequence[Hook] = (),
             info: RunInfo | None = None, *, reset: bool = True) -> RunSummary:
    """Run ``source`` through ``pipeline`` into ``sink`` until one of them ends the run.

    ``hooks`` see every tick (:meth:`Hook.step`) and the start and end of the run; ``end`` is
    called on every exit path, so a recorder closes its file after an exception or a Ctrl-C too.
    ``reset`` forgets the planner's state first (a new run).
    """
    t0 = _time.perf_counter()
    if reset:
        pipeline.reset()
    info = info or RunInfo(source=type(source).__name__)
    for h in hooks:
        h.start(info)
    ticks = frames = 0
    outcome = "interrupted"
    try:
        while (tick := source.next()) is not None:
            result = None
            command = STOP
            if tick.frame is not None:
                result = pipeline.tick(tick.frame, tick.time, tick.goal_robot, tick.velocity_robot, tick.period,
                                       hold=tick.hold, hold_kind=tick.hold_kind)
                frames += result.new_frame
                command = result.command
            ticks += 1
            over = sink.apply(command, tick)  # first: no hook delays the command
            if hooks:  # (no Step to build for nobody)
                step = Step(tick, result, command, result is not None and result.new_frame)
                for h in hooks:
                    h.step(step)
            if over:
                break
        outcome = sink.outcome or source.outcome or "ended"
    finally:
        summary = RunSummary(outcome, ticks, frames, _time.perf_counter() - t0)
        for h in hooks:
            h.end(summary)
    return summary
