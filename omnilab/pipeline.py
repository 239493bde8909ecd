"""One per-frame pipeline for every source of frames (design.md, "one pipeline, three sources").

The simulator, a recorded run and the real robot all feed the same :class:`Pipeline`: a frame
(a BGR image from the omni camera, or an already measured :class:`~omnilab.scan.Scan`) goes in,
the vision stage turns an image into scan lines, the planner (DWA, APF, DWA+APF or SPA) turns
the scan, the goal and the current velocity into a :class:`~omnilab.planning.base.Command`.
A frame the vision stage marks unusable (``result.ok`` False: too dark, washed out, uniform, or
a self-mask that leaves the robot blind) is never driven on: the command is a stop until the
next good frame. So are frozen frames (the same pixels ``frozen_frames`` times in a row) and,
when the caller says what time it is (``step(..., now=...)``), stale ones (older than
``max_age``): one :class:`~omnilab.vision.health.FrameWatch` per pipeline (:mod:`omnilab.vision.health`).
``PipelineResult.problem`` says why a frame was not driven on, ``stop`` its kind.
:meth:`Pipeline.tick` is the run loop's entry: one control tick on the newest frame, vision only
when the frame is new, and every tick judged: the frame's verdict carried to the ticks that
re-plan on it, its age (the tick's time minus its capture time) checked on each. When the vision stage's
``blind_memory`` is above 0 s, the pipeline keeps a :class:`~omnilab.scan.BlindMemory`: the
obstacles seen near the robot, moved by its own motion (the velocity given each step) and
forgotten after that time, fill the stretch of floor the robot's body hides along each line
(and the lines the mask leaves unusable);
``PipelineResult.scan`` is the scan so filled (what the planner saw).
Whoever owns the frame source only supplies frames and applies the commands; the pipeline
never knows where a frame came from.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from omnilab.planning.base import STOP, Command, Planner, PlanResult, make_record
from omnilab.scan import BlindMemory, Scan, line_angles
from omnilab.vision.health import FrameWatch, HealthParams, frame_digest, problem_kind


class PipelineError(ValueError):
    """A frame or an argument the pipeline cannot use; the message says what is wrong."""


@dataclass(frozen=True, eq=False)
class PipelineResult:
    """What one frame produced: every stage's debug record and the command to send.

    ``vision`` is the vision stage's result (masks, blobs, scan, timings) or None when the
    source was already a scan; ``scan`` is the scan the planner saw; ``plan`` the planner's
    result (command and the method's debug record); ``timings`` wall-clock seconds per stage.
    """

    vision: Any
    scan: Scan
    plan: PlanResult
    time: float  # s, capture time of the frame
    timings: tuple[tuple[str, float], ...] = ()  # (stage, wall s)
    problem: str = ""  # why the frame was not driven on (the command is then a stop); "" = healthy
    frame_index: int | None = None  # the source's index of the frame this tick used (tick results)
    age: float = math.nan  # s, the tick's time minus that frame's capture time (one clock)
    new_frame: bool = True  # vision ran on the frame this tick (False: a tick re-planning on it)
    stop: str = ""  # the kind of ``problem`` ("dark", "stale", ..., or the source's hold kind); "" = drove

    @property
    def stopped_for_health(self) -> bool:
        return bool(self.problem)

    @property
    def command(self) -> Command:
        return self.plan.command


def _as_vector(name: str, value: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    a = np.asarray(value, dtype=float)
    if a.shape != (n,):
        raise PipelineError(f"{name} must have shape ({n},), got {a.shape}")
    if not all(map(math.isfinite, a.tolist())):  # n <= 3 numbers: plain floats are quicker than numpy
        raise PipelineError(f"{name} must be finite, got {a}")
    return a


class Pipeline:
    """Vision (optional) then a planner, per frame.

    ``planner`` is any :class:`~omnilab.planning.base.Planner`; ``vision`` an object with
    ``process(image_bgr, time) -> result`` whose ``result.scan`` is a Scan
    (:class:`omnilab.vision.stage.Vision`), needed only when images are fed in. ``health`` sets
    the frozen and stale limits (default: the vision stage's ``params.health``, else
    :class:`~omnilab.vision.health.HealthParams`).
    """

    def __init__(self, planner: Planner, vision: Any | None = None, health: HealthParams | None = None) -> None:
        if not hasattr(planner, "step"):
            raise PipelineError(f"planner must implement Planner.step, got {type(planner).__name__}")
        if health is None:
            health = getattr(getattr(vision, "params", None), "health", None)
            health = health if isinstance(health, HealthParams) else HealthParams()
        if not isinstance(health, HealthParams):
            raise PipelineError(f"health must be HealthParams, got {type(health).__name__}")
        self.planner = planner
        self.vision = vision
        self.watch = FrameWatch(health)
        vp = getattr(vision, "params", None)
        hold = float(getattr(vp, "blind_memory", 0.0) or 0.0)
        # the blind zone's memory (omnilab.scan.BlindMemory), when the vision stage asks for one
        self.memory = BlindMemory(hold, float(getattr(vp, "blind_memory_reach", 1.0))) if hold > 0 else None
        self._held: _Held | None = None

    def reset(self) -> None:
        """Forget the planner's state and the frame watch's history (before a new run)."""
        self.planner.reset()
        self.watch.reset()
        self._held = None
        if self.memory is not None:
            self.memory.reset()

    def warm_up(self) -> float:
        """Run the vision stage once on a grey frame of its calibration's size and the planner on
        the scan it gives, then forget both (:meth:`reset`). Their compiled kernels (numba) are
        compiled on the first run after an install or a change, 10-20 s, and loaded from the cache
        after that: a robot should spend that before its first control period, not in it. Returns
        the seconds taken."""
        t0 = _time.perf_counter()
        cal = getattr(self.vision, "cal", None)
        if cal is not None:
            scan = self.vision.process(np.full((cal.image_height, cal.image_width, 3), 100, np.uint8)).scan
        else:
            angles = line_angles()
            scan = Scan(angles=angles, ranges=np.full(angles.shape, np.inf), boundary=np.full(angles.shape, np.inf))
        self.planner.step(scan, np.array([1.0, 0.0]), np.zeros(3), 0.05)
        self.reset()
        return _time.perf_counter() - t0

    def perceive(self, source: Scan | NDArray[np.uint8], time: float = 0.0) -> tuple[Any, Scan, float]:
        """The scan behind ``source``: (vision result or None, scan, wall s spent)."""
        if isinstance(source, Scan):
            return None, source, 0.0
        image = np.asarray(source)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise PipelineError(
                f"a frame must be a Scan or a (H, W, 3) uint8 BGR image, got {image.dtype} {image.shape}")
        if self.vision is None:
            raise PipelineError("an image was given but this pipeline has no vision stage")
        t0 = _time.perf_counter()
        result = self.vision.process(image, time=time)
        return result, result.scan, _time.perf_counter() - t0

    def step(self, source: Scan | NDArray[np.uint8], goal_robot: NDArray[np.float64],
             velocity_robot: NDArray[np.float64], dt: float, time: float = 0.0,
             now: float | None = None) -> PipelineResult:
        """One frame: ``source`` a Scan or a (H, W, 3) uint8 BGR image; ``goal_robot`` (2,) m
        and ``velocity_robot`` (3,) (vx m/s, vy m/s, omega rad/s) in the robot frame; ``dt`` s the
        control period; ``time`` s the frame's capture time; ``now`` s the current time on the
        same clock (given: a frame older than ``max_age`` is stale and stopped on)."""
        if now is not None and not np.isfinite(now):
            raise PipelineError(f"now must be a finite time in s, got {now}")
        goal, vel = self._check(goal_robot, velocity_robot, dt)
        vision, scan, t_vision, image_problem, frozen = self._judge(source, time)
        stale = "" if now is None else self.watch.stale(float(now) - float(time))
        return self._decide(vision, scan, t_vision, image_problem or frozen or stale, goal, vel, dt, time)

    def tick(self, frame: Any, now: float, goal_robot: NDArray[np.float64], velocity_robot: NDArray[np.float64],
             dt: float, hold: str = "", hold_kind: str = "") -> PipelineResult:
        """One control tick on ``frame`` (an :class:`omnilab.loop.Frame`: data, index, capture
        time) at ``now`` s, the tick's time on the frame's clock. Vision runs when the frame is
        new (its index differs from the last tick's); a tick that re-plans on the last frame
        carries that frame's verdict (``HealthParams.carry_verdict``; frozen always) and its
        growing age. No tick drives on a frame with a problem, older than ``max_age``, or when
        the source says ``hold`` (why the robot must not drive: an e-stop, a base fault; its
        ``hold_kind`` becomes the result's ``stop``)."""
        if not math.isfinite(now):
            raise PipelineError(f"now must be a finite time in s, got {now}")
        goal, vel = self._check(goal_robot, velocity_robot, dt)
        held = self._held
        new = held is None or frame.index != held.index
        if new:
            vision, scan, t_vision, image_problem, frozen = self._judge(frame.data, frame.capture_time)
        else:
            vision, scan, t_vision, image_problem, frozen = None, held.scan, 0.0, held.image_problem, held.frozen
            if not self.watch.params.carry_verdict:
                image_problem = ""  # as runs before carry_verdict: a re-planning tick saw only the scan
        age = float(now) - float(frame.capture_time)
        problem = hold or image_problem or frozen or self.watch.stale(age)
        kind = (hold_kind or "hold") if hold else problem_kind(problem)
        result = self._decide(vision, scan, t_vision, problem, goal, vel, dt, frame.capture_time,
                              "held" if hold else "frame unusable",
                              frame_index=int(frame.index), age=age, new_frame=new, stop=kind)
        self._held = _Held(int(frame.index), result.scan, image_problem if new else held.image_problem, frozen)
        return result

    def _check(self, goal_robot: NDArray[np.float64], velocity_robot: NDArray[np.float64],
               dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        goal = _as_vector("goal_robot", goal_robot, 2)
        vel = _as_vector("velocity_robot", velocity_robot, 3)
        if not (math.isfinite(dt) and dt > 0):
            raise PipelineError(f"dt must be a positive number of seconds, got {dt}")
        return goal, vel

    def _judge(self, source: Scan | NDArray[np.uint8], time: float) -> tuple[Any, Scan, float, str, str]:
        """A new frame's verdict: (vision result, scan, wall s, image problem, frozen problem)."""
        vision, scan, t_vision = self.perceive(source, time)
        image_problem = ""
        if vision is not None and not getattr(vision, "ok", True):
            image_problem = str(getattr(vision, "problem", "")) or "frame unusable"
        frozen = self.watch.frozen(None if isinstance(source, Scan) else frame_digest(source))
        return vision, scan, t_vision, image_problem, frozen

    def _decide(self, vision: Any, scan: Scan, t_vision: float, problem: str, goal: NDArray[np.float64],
                vel: NDArray[np.float64], dt: float, time: float, label: str = "frame unusable",
                **tick_fields: Any) -> PipelineResult:
        """The plan on ``scan`` (vision None: a re-planning tick, the blind memory not moved), or a
        stop when there is a ``problem``; ``tick_fields`` are the result's fields of a tick."""
        t0 = _time.perf_counter()
        if problem:
            # An unhealthy frame is never driven on: stop until the next good one.
            plan = PlanResult(STOP, debug=f"{label}: {problem}")
        else:
            if self.memory is not None and vision is not None and hasattr(vision, "blind_ranges"):
                scan = self.memory.update(scan, vision.blind_ranges, vision.at_body_edge, vel,
                                          getattr(vision, "guessed", None))
            plan = self.planner.step(scan, goal, vel, float(dt))
        t_plan = _time.perf_counter() - t0
        fields = {"frame_index": None, "age": math.nan, "new_frame": True, "stop": "", **tick_fields}
        return make_record(PipelineResult, vision=vision, scan=scan, plan=plan, time=float(time),
                           timings=(("vision", t_vision), ("plan", t_plan)), problem=problem, **fields)


@dataclass(frozen=True, eq=False, slots=True)
class _Held:
    """The frame the last tick used: re-planning ticks use its scan and carry its verdict."""

    index: int
    scan: Scan  # the scan the planner saw on it (the blind memory's filling included)
    image_problem: str
    frozen: str
