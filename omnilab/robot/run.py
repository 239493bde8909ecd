"""The avoidance run on the robot: camera + base odometry as the loop's source, the driver as its sink.

The same :func:`omnilab.loop.run_loop` that runs the simulator runs the robot:

- :class:`RobotSource` paces the control ticks (``control_rate``), takes the newest camera
  frame (a grabber thread keeps reading the camera), and reads the driver's odometry for the
  goal direction (the goal is given in the start pose's robot frame) and the velocity. It ends
  the run on arrival (odometry within ``goal_tolerance``), on the time limit, on a camera that
  fails, or on a fault or e-stop of the base.
- :class:`BaseSink` hands each command to the :class:`~omnilab.robot.base.BaseDriver` (which
  refuses NaN or out-of-limit commands itself) and ends the run when the base reports a fault.

:func:`emulated_robot` builds the whole robot out of the simulator for tests and notebooks: a
:class:`~omnilab.sim.world.World` moved by the emulated controller on a pty, the simulator's
camera looking from the world's pose, and a driver on that pty, so commands and encoder counts
cross real serial bytes. ``rate > 1`` runs that world faster than real time (every part shares
one :class:`~omnilab.robot.clock.Clock`).

Frame health (washed-out, uniform, frozen or stale frames) is the pipeline's to judge; the
source reports the camera's own counts (dropped, late) in ``Tick.extras``.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from omnilab.geometry import Pose2
from omnilab.loop import Frame, Hook, RunInfo, RunSummary, Tick, run_loop
from omnilab.params import Params, ParamsError, check_positive
from omnilab.pipeline import Pipeline
from omnilab.planning.base import STOP, Command
from omnilab.robot.base import BaseDriver, fault_kind
from omnilab.robot.camera import CameraSource
from omnilab.robot.clock import Clock
from omnilab.vision.goal import DestinationTracker

# s, the interpreter's switch interval during a run on the robot (Python's default: 5 ms). A thread
# that wakes (the driver's 50 Hz sender) waits this long for the interpreter lock before it asks the
# thread holding it (the control loop, the camera) to let go: a 20 ms send period jittered by 5 ms.
SWITCH_INTERVAL = 0.0005


@dataclass(frozen=True)
class RobotRunParams(Params):
    """How a run on the robot is paced and when it ends."""

    control_rate: float = 20.0  # Hz, planner and command rate
    time_limit: float = 60.0  # s
    goal_tolerance: float = 0.15  # m, odometry distance to the goal that counts as arrival

    def __post_init__(self) -> None:
        for name in ("control_rate", "time_limit", "goal_tolerance"):
            check_positive(name, getattr(self, name))

    @classmethod
    def from_config(cls, cfg: Any) -> RobotRunParams:
        """The pacing and end rules of a :class:`~omnilab.runfile.RunConfig` (``timing.control_rate``,
        ``trial.time_limit``, ``trial.goal_tolerance``)."""
        return cls(cfg.timing.control_rate, cfg.trial.time_limit, cfg.trial.goal_tolerance)


class FrameGrabber:
    """Reads a camera in a thread and keeps the newest frame (a live camera must be read all the
    time or its buffers fill). Sources that render on demand are read at ``fps``."""

    def __init__(self, camera: CameraSource, clock: Clock, paced: bool) -> None:
        self.camera, self.clock, self.paced = camera, clock, paced
        self.latest: Frame | None = None
        self.error: str | None = None
        self.ended = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="omnilab-camera", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period = 1.0 / self.camera.params.fps
        t_next = self.clock.now()
        try:
            while not self._stop.is_set():
                frame = self.camera.read()
                if frame is None:
                    self.ended = True
                    return
                self.latest = frame
                if self.paced:
                    t_next += period
                    self._stop.wait(self.clock.to_wall(t_next - self.clock.now()))
        except Exception as exc:  # never lost in the thread (a CameraError or worse): the source reports it
            self.error = f"camera failed: {type(exc).__name__}: {exc}"

    def stop(self) -> bool:
        """Stop reading; False when the camera's read has not returned within 2 s (a camera that
        stalls inside its driver: the thread cannot be joined)."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        return not self._thread.is_alive()


class RobotSource:
    """Camera frames and the base's odometry, one :class:`~omnilab.loop.Tick` per control period."""

    def __init__(self, camera: CameraSource, driver: BaseDriver, goal_start: Sequence[float],
                 params: RobotRunParams = RobotRunParams(),  # noqa: B008 (frozen)
                 truth: Any = None, tracker: DestinationTracker | None = None) -> None:
        self.camera, self.driver, self.params = camera, driver, params
        self.clock = driver.clock
        self.goal_start = np.asarray(goal_start, dtype=float).reshape(2)
        self.tracker = tracker  # the destination as the camera sees the goal (trial.destination "goal_seen")
        self._tracked: Any = None  # the last frame the tracker looked at
        self.truth = truth  # callable -> the true pose (an emulated robot's world), for hooks only
        self.outcome: str | None = None
        self.period = 1.0 / params.control_rate
        paced = getattr(camera, "time_base", "camera") != "camera"
        self.grabber = FrameGrabber(camera, self.clock, paced)
        self.t0: float | None = None
        self.index = 0
        self._ending: str | None = None
        self.camera_stuck = False  # after close(): the camera's read never returned
        driver.reset_odometry()

    def next(self) -> Tick | None:
        if self._ending is not None:  # the tick before said why it held: now the run ends
            self.outcome = self._ending
            return None
        now = self.clock.now()
        if self.t0 is None:
            self.t0 = now
        else:
            self.clock.sleep_until(self.t0 + self.index * self.period)
            now = self.clock.now()
        if self.driver.signalled is not None:  # the driver's signal handler stopped the base and closed it
            self.outcome = f"interrupted ({signal.Signals(self.driver.signalled).name})"
            return None
        status = self.driver.status()
        pose = status.pose
        frame = self.grabber.latest
        if self.tracker is not None and frame is not None and frame is not self._tracked:
            self._tracked = frame
            self.tracker.update(frame.data, pose)
            self.goal_start = self.tracker.goal
        goal_robot = pose.to_local(self.goal_start[None, :])[0]
        hold, kind = "", ""
        if status.estop:
            hold, kind, self._ending = status.fault or "e-stop", "e-stop", "e-stop"
        elif status.fault:
            hold, kind = status.fault, fault_kind(status.faults, status.fault)
            self._ending = f"base fault: {status.fault}"
        elif self.grabber.error:
            hold, kind, self._ending = self.grabber.error, "camera lost", self.grabber.error
        elif self.grabber.ended:
            hold, kind, self._ending = "camera ended", "camera lost", "camera ended"
        elif math.hypot(*goal_robot) <= self.params.goal_tolerance:
            self.outcome = "success"
        elif now - self.t0 >= self.params.time_limit:
            self.outcome = "timeout"
        if self.outcome is not None:
            return None
        flags = self.camera.last
        extras = {"encoders": status.encoder_totals, "wheel_speeds": status.wheel_speeds,
                  "imu_yaw": status.imu_yaw, "base_status": status.line(),
                  "sent": {"pwm": status.pwm, "driving": status.driving, "frames_sent": status.frames_sent,
                           "watchdog": status.watchdog, "estop": status.estop},
                  "camera_dropped": self.camera.stats.dropped, "camera_late": self.camera.stats.late,
                  "frame_late": bool(flags.late) if flags is not None else False,
                  "odometry_gaps": status.encoder_gaps, "encoder_frames_estimated": status.encoder_estimated,
                  "monotonic": self.clock.to_monotonic(now)}  # the tick's time as time.monotonic() (other processes)
        if self.tracker is not None:
            extras["goal_sightings"] = self.tracker.sightings  # frames whose goal sighting set the destination
        # one clock: the tick's time is the driver's clock, on which the camera stamps its frames
        tick = Tick(index=self.index, time=now, frame=frame, goal_robot=goal_robot,
                    velocity_robot=np.asarray(status.velocity, dtype=float), period=self.period,
                    pose=pose, truth=self.truth() if self.truth is not None else None, extras=extras,
                    hold=hold, hold_kind=kind)
        self.index += 1
        return tick

    def close(self) -> None:
        self.camera_stuck = not self.grabber.stop()


class BaseSink:
    """The driver as the loop's sink: each command goes to the base; a fault ends the run.

    A command is sent no longer than the tick's frame is young enough to drive on: until its
    capture time plus ``max_age`` s (the driver's ``valid_until``; the tick's time and the frame's
    capture time are on the driver's clock). The loop's own stale check stops the base at its
    next tick after that; the deadline holds also when that tick comes late (a loaded computer
    runs the real-time sender, not the loop)."""

    def __init__(self, driver: BaseDriver, max_age: float = math.inf) -> None:
        self.driver = driver
        self.max_age = max_age
        self.outcome: str | None = None
        self.commands: list[tuple[float, float, float, float]] = []  # (run time s, vx, vy, omega) sent
        self._t0: float | None = None  # the first tick's time

    def apply(self, command: Command, tick: Tick) -> bool:
        """Send ``command``. A fault or an e-stop of the base is not this sink's to end the run on:
        the driver already sends only stop frames, and the source's next tick holds with the
        reason (so the recording says it) before the run ends."""
        if self.driver.closed:  # closed by a signal handler (after its stop frames): the run is over
            self.outcome = "driver closed"
            return True
        valid_until = tick.frame.capture_time + self.max_age if tick.frame is not None else math.inf
        self.driver.command(command, valid_until=valid_until)
        if self._t0 is None:
            self._t0 = tick.time
        self.commands.append((tick.time - self._t0, command.vx, command.vy, command.omega))
        return False


class StopLog(Hook):
    """Counts the ticks that did not drive by kind of reason (the end of ``robot run`` prints
    them) and says the first of each kind when it happens (``say``, e.g. print to stderr)."""

    def __init__(self, say: Any = None) -> None:
        self.say = say
        self.counts: dict[str, int] = {}
        self.first: dict[str, tuple[float, str]] = {}  # kind -> (tick time s, the full reason)

    def step(self, step: Any) -> None:
        r = step.result
        kind = "no frame yet" if r is None else r.stop
        if not kind:
            return
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if kind not in self.first:
            why = step.tick.hold or ("no frame yet" if r is None else r.problem)
            self.first[kind] = (float(step.tick.time), why)
            if self.say is not None:
                self.say(f"stop ({kind}) at tick {step.tick.index}: {why}")

    def line(self) -> str:
        """``stops: frozen 12, stale 3`` (or ``stops: none``)."""
        if not self.counts:
            return "stops: none"
        return "stops: " + ", ".join(f"{k} {n}" for k, n in sorted(self.counts.items(), key=lambda kv: -kv[1]))


@dataclass(frozen=True, eq=False)
class RobotRunResult:
    """How a run on the robot went."""

    summary: RunSummary
    outcome: str
    odometry: np.ndarray  # (T, 4) run time s (from the first tick), x m, y m, theta rad (start frame), per tick
    truth: np.ndarray  # (T, 4) the true pose per tick (an emulated robot's world), else empty
    commands: np.ndarray  # (T, 4) run time s, vx, vy, omega
    faults: tuple[Any, ...]  # the driver's faults
    stops: dict[str, int] = field(default_factory=dict)  # ticks that did not drive, by kind of reason
    first_stops: dict[str, tuple[float, str]] = field(default_factory=dict)  # kind -> (time s, reason)
    exit_status: int | None = None  # 130 after Ctrl-C / SIGINT, 143 after SIGTERM (the run was stopped), else None
    camera_stuck: bool = False  # the camera's read never returned (its thread is still inside the camera driver)


class _Track(Hook):
    def __init__(self) -> None:
        self.odometry: list[tuple[float, float, float, float]] = []
        self.truth: list[tuple[float, float, float, float]] = []
        self.summary = RunSummary("interrupted", 0, 0, 0.0)
        self.t0: float | None = None

    def end(self, summary: RunSummary) -> None:
        self.summary = summary

    def step(self, step: Any) -> None:
        t = step.tick
        if self.t0 is None:
            self.t0 = t.time
        rt = t.time - self.t0  # run time, from the first tick
        if t.pose is not None:
            self.odometry.append((rt, t.pose.x, t.pose.y, t.pose.theta))
        if isinstance(t.truth, Pose2):
            self.truth.append((rt, t.truth.x, t.truth.y, t.truth.theta))


def robot_config(cfg: Any = None) -> Any:
    """The run file ``cfg`` as the robot runs it (default: all defaults, camera perception): a tick
    re-planning on a frame always carries that frame's verdict (``vision.health.carry_verdict``),
    and the frozen-frame check is on (``vision.health.frozen_frames`` >= 2, refused otherwise)."""
    from omnilab.runfile import RunConfig
    from omnilab.vision.health import HealthParams

    cfg = cfg or RunConfig(perception="camera")
    h = cfg.vision.health
    if not h.frozen_frames:
        if "frozen_frames" in ((cfg.given_dict().get("vision") or {}).get("health") or {}):
            raise ParamsError("vision.health.frozen_frames = 0 switches off the frozen-frame check, which a run "
                              "on the robot always makes: set it to 2 or more (default 5)")
        # filled in for the simulator's noiseless synthetic camera (runfile.expand_presets), which
        # repeats its frame while the robot stands; a real camera never does: the check's default,
        # given (so that no expansion fills it in again)
        cfg = cfg.updated(("vision.health.frozen_frames", HealthParams().frozen_frames))
    if not h.max_age > 0:
        raise ParamsError("vision.health.max_age = 0 switches off the stale-frame check, which a run on the "
                          "robot always makes: set it in s (default 0.5)")
    if not cfg.vision.health.carry_verdict:
        cfg = cfg.updated(("vision.health.carry_verdict", True))
    return cfg


def destination_tracker(cfg: Any, cal: Any, given: Sequence[float], fs: Any = None) -> DestinationTracker:
    """The tracker of the destination in front of the yellow goal as the camera ``cal`` sees it
    (``trial.destination: goal_seen``): the goal's width and the destination's distance in front
    of the goal line from the field ``fs`` (default: the challenge's field)."""
    from omnilab.sim.field import GOAL_WALL, FieldSpec
    from omnilab.vision.goal import GoalFinder

    if cal is None:
        raise ParamsError("trial.destination goal_seen needs the camera's calibration (the vision stage's)")
    fs = fs or FieldSpec()
    return DestinationTracker(GoalFinder(cal, cfg.vision), np.asarray(given, dtype=float), fs.goal_width + 2 * GOAL_WALL,
                              fs.end_line_x - fs.destination_x)


def robot_pipeline(cfg: Any = None) -> Pipeline:
    """The pipeline of a run file (:class:`~omnilab.runfile.RunConfig`, default: all defaults)
    as the robot runs it (:func:`robot_config`): its method's planner within its limits, the
    vision stage seeing through its ``calibration`` (give the robot camera's own in the run file;
    the packaged default otherwise), and frame health by the run file's ``vision.health`` (the
    frozen-frame check included, whatever the simulator's ``noise`` says)."""
    cfg = robot_config(cfg)
    return Pipeline(cfg.build_planner(), cfg.build_vision(), health=cfg.vision.health)


def run_robot(driver: BaseDriver, camera: CameraSource, goal_start: Sequence[float], cfg: Any = None, *,
              hooks: Sequence[Hook] = (), truth: Any = None, pipeline: Pipeline | None = None,
              layout: Any = None, say: Any = None, switch_interval: float | None = SWITCH_INTERVAL) -> RobotRunResult:
    """One avoidance run on the robot as run file ``cfg`` describes it (method, speed, limits,
    vision, calibration, control rate, time limit, goal tolerance; default: all defaults).
    ``goal_start``: the goal (2,) m in the start pose's robot frame; ``truth``: a callable giving
    the true pose (an emulated robot), for hooks only; ``pipeline`` replaces the one of ``cfg``;
    ``say`` is told the first stop of each kind when it happens (a text).
    The pipeline's compiled kernels are readied first (:meth:`Pipeline.warm_up`: 10-20 s on the
    first run after an install, well under a second later), before the camera starts and the
    first control period. The base is told to stop on every way out (the driver stays open:
    close it, or use it in a ``with`` block). A Ctrl-C (KeyboardInterrupt) or the SIGTERM the
    driver turns into ``SystemExit`` ends the run, not the caller: the result says so
    (``exit_status`` 130 or 143, the status a shell expects).
    While the run goes the interpreter's switch interval is ``switch_interval`` (:data:`SWITCH_INTERVAL`,
    0.5 ms; None leaves it), restored after: the driver's sender gets the interpreter lock sooner."""
    cfg = robot_config(cfg)
    raising, driver.raise_on_signal = driver.raise_on_signal, False  # the loop ends on a signal itself
    interval = sys.getswitchinterval()
    if switch_interval is not None:
        sys.setswitchinterval(switch_interval)
    try:
        return _run_robot(driver, camera, goal_start, cfg, hooks, truth, pipeline, layout, say)
    finally:
        sys.setswitchinterval(interval)
        driver.raise_on_signal = raising


def _run_robot(driver: BaseDriver, camera: CameraSource, goal_start: Sequence[float], cfg: Any,
               hooks: Sequence[Hook], truth: Any, pipeline: Pipeline | None, layout: Any,
               say: Any) -> RobotRunResult:
    from omnilab.runfile import config_hash

    pipeline = pipeline or robot_pipeline(cfg)
    pipeline.warm_up()  # compiled now, not in the first control period
    tracker = None
    if cfg.trial.destination == "goal_seen":
        tracker = destination_tracker(cfg, getattr(pipeline.vision, "cal", None), goal_start,
                                      layout.field if layout is not None else None)
    source = RobotSource(camera, driver, goal_start, RobotRunParams.from_config(cfg), truth, tracker)
    sink = BaseSink(driver, pipeline.watch.params.max_age)
    track = _Track()
    stops = StopLog(say)
    vision = pipeline.vision
    info = RunInfo(source="robot", config=cfg.to_dict(), config_hash=config_hash(cfg), layout=layout,
                   calibration=getattr(vision, "cal", None), method=getattr(pipeline.planner, "name", cfg.method))
    exit_status = None
    try:
        run_loop(source, pipeline, sink, [track, stops, *hooks], info)
    except KeyboardInterrupt:  # Ctrl-C / SIGINT (the driver's handler has sent its stop frames)
        exit_status = 130
    except SystemExit as exc:  # SIGTERM through the driver's handler: SystemExit(143)
        exit_status = exc.code if isinstance(exc.code, int) else 1
    finally:
        if not driver.closed:  # closed already by a signal handler: it sent its stop frames
            driver.command(STOP)
        source.close()
    if driver.signalled is not None:
        exit_status = 128 + int(driver.signalled)
    summary = track.summary
    outcome = summary.outcome
    if exit_status is not None:
        outcome = "interrupted (SIGINT)" if exit_status == 130 else f"terminated (exit {exit_status})"
        if exit_status == 128 + signal.SIGTERM:
            outcome = "terminated (SIGTERM)"
    return RobotRunResult(summary, outcome, np.array(track.odometry).reshape(-1, 4),
                          np.array(track.truth).reshape(-1, 4), np.array(sink.commands).reshape(-1, 4),
                          driver.status().faults, dict(stops.counts), dict(stops.first), exit_status,
                          source.camera_stuck)


# --- the robot made of the simulator ------------------------------------------------------------
@dataclass
class EmulatedRobot:
    """A simulated robot behind real serial bytes (see :func:`emulated_robot`)."""

    emulator: Any  # omnilab.robot.emulator.Emulator (its world is the truth)
    driver: BaseDriver
    camera: CameraSource
    layout: Any
    clock: Clock

    def true_pose(self) -> Pose2:
        with self.emulator.lock:
            return self.emulator.world.pose

    @property
    def goal_start(self) -> np.ndarray:
        """The destination in the start pose's robot frame."""
        fs = self.layout.field
        start = Pose2(fs.start_x, 0.0, 0.0)
        return start.to_local(fs.destination[None, :])[0]

    def close(self) -> None:
        self.driver.close()
        self.emulator.stop()

    def __enter__(self) -> EmulatedRobot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def emulated_robot(layout: Any, rate: float = 1.0, faults: Any = None, controller: Any = None,
                   base_params: Any = None, seed: int = 0, dry_run: bool = False,
                   cfg: Any = None) -> EmulatedRobot:
    """The simulator's robot on ``layout`` behind an emulated controller on a pty (see the module
    docstring): world, emulator, driver (on the pty) and the simulated camera (``cfg``'s true
    camera, scan lines and frame rate). The emulator runs in a thread of this process; ``rate``
    speeds up the shared clock."""
    from omnilab.robot.base import BaseParams
    from omnilab.robot.camera import CameraParams, SimCameraSource
    from omnilab.robot.emulator import ControllerParams, Emulator, Faults, world_robot_params
    from omnilab.runfile import RunConfig
    from omnilab.sim.render import OmniCamera
    from omnilab.sim.world import RobotParams, World, WorldParams

    cfg = cfg or RunConfig(perception="camera")
    clock = Clock(rate)
    world = World(layout, world_robot_params(RobotParams()), WorldParams(dt=0.005), seed=seed)
    em = Emulator(controller or ControllerParams(), faults or Faults(seed=seed), world=world, clock=clock)
    em.start()
    cam = OmniCamera(cfg.true_camera(), layout, n_lines=cfg.vision.n_lines, max_range=cfg.vision.max_range)

    def pose() -> Pose2:
        with em.lock:
            return em.world.pose  # the emulator's world: reset_world puts in a new one

    cam.render(pose())  # the first frame builds the renderer's tables (and compiles): not in the run
    # a sensor's noise (0 or 1 grey level a pixel): two frames of a standing robot differ, as on the
    # robot, where the frozen-frame check always runs
    camera = SimCameraSource(cam, pose, CameraParams(fps=cfg.timing.camera_fps), clock,
                             sensor_noise=np.random.default_rng(seed))
    # The emulator is a thread of this process: when the whole process stalls (a loaded machine)
    # the controller falls silent with it, for ``rate`` times longer in run time. The default
    # controller-silent timeout of an emulated robot is therefore 1 s of wall time.
    params = base_params or BaseParams(link_timeout=1.0 * max(rate, 1.0))
    driver = BaseDriver(em.port, params, clock=clock, handle_signals=False,
                        dry_run=dry_run)
    return EmulatedRobot(em, driver, camera, layout, clock)



