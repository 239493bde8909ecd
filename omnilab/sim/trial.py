"""One trial of the FIRA avoidance challenge: the simulator as the source and sink of the run loop.

A trial (the paper's section 4): eight boxes placed at random (from a seed), the robot starts at
the blue end facing +x and must reach the destination without touching a box or crossing a red
boundary line. It ends when the robot is within ``goal_tolerance`` of the destination (success),
touches anything (``World.contacts``), crosses a boundary line, is stuck (moved less than
``stall_distance`` in the last ``stall_time`` s: trapped in a local minimum or rocking in place;
``stall_time = 0`` turns it off), or runs out of time.

:class:`SimRun` is both the frame source and the command sink of :func:`omnilab.loop.run_loop`;
the per-frame work is the :class:`~omnilab.pipeline.Pipeline` that also runs on recordings and
on the robot. Perception modes:

- ``exact``: the simulator's ray-cast scan (optionally with range noise and dropouts).
- ``camera``: the synthetic omni camera renders each frame, the vision stage turns it into scan
  lines through the calibration: the whole pipeline as on the robot.

The goal direction and the velocity the planner is given come from where the robot believes it
is: the true pose and velocity by default (``trial.localisation = "true"``; the paper does not say
how its robot localised), or dead reckoning from the wheel encoders and the IMU (``"odometry"``).

The simulated base is the one the run file describes: its speed, turn rate and accelerations
are the run's ``limits`` (:meth:`omnilab.sim.world.RobotParams.with_limits`); body, motors and
carpet are :class:`~omnilab.sim.world.RobotParams`' defaults.

Timing is explicit: frames are captured at ``camera_fps``, each becomes usable ``latency`` s after
capture, the planner runs at ``control_rate`` on the newest usable frame (vision runs once per
frame), and the base holds each command until the next tick.

Reproducibility: a trial is a pure function of its :class:`~omnilab.runfile.RunConfig`. The
layout comes from the layout seed (so every method meets the same layouts), the simulator, the
sensor and the camera noise from independent streams spawned by ``SeedSequence(seed)``.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import time as _time
import traceback
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from omnilab.loop import Frame, Hook, RunInfo, Tick, run_loop
from omnilab.params import ParamsError
from omnilab.pipeline import Pipeline
from omnilab.planning.base import Command, Planner
from omnilab.runfile import RunConfig, config_hash
from omnilab.sim.field import Layout
from omnilab.sim.metrics import TrialMetrics, trial_metrics

OUTCOMES = ("success", "contact", "boundary", "stuck", "timeout")
EPS = 1e-9  # s, tolerance of time comparisons


@dataclass(frozen=True, eq=False)
class TrialResult:
    """One trial: its outcome, metrics and the samples they came from (at the control rate)."""

    seed: int
    method: str
    perception: str
    outcome: str  # "success" | "contact" | "boundary" | "stuck" | "timeout"
    metrics: TrialMetrics
    times: NDArray[np.float64]  # (T,) s
    poses: NDArray[np.float64]  # (T, 3) world (x m, y m, theta rad), true
    v_world: NDArray[np.float64]  # (T, 3) true world velocity (vx, vy m/s, omega rad/s)
    commands: NDArray[np.float64]  # (T, 3) commanded (vx, vy, omega) robot frame
    contacts: tuple[Any, ...]  # the simulator's Contact records
    layout: Layout
    config: RunConfig
    wall_time: float = 0.0  # s, wall clock spent (not part of the result's identity)
    frames: int = 0  # camera/sensor frames captured

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    def same_as(self, other: TrialResult) -> bool:
        """Bit-for-bit equality of everything but the wall time."""
        return (self.seed == other.seed and self.method == other.method
                and self.perception == other.perception and self.outcome == other.outcome
                and _same_fields(self.metrics, other.metrics) and self.frames == other.frames
                and all(np.array_equal(getattr(self, k), getattr(other, k))
                        for k in ("times", "poses", "v_world", "commands")))


def _same_fields(a: Any, b: Any) -> bool:
    """Dataclass equality where nan equals nan."""
    return type(a) is type(b) and all(
        x == y or (isinstance(x, float) and isinstance(y, float) and np.isnan(x) and np.isnan(y))
        for x, y in zip(dataclasses.astuple(a), dataclasses.astuple(b)))


def seed_streams(seed: int, n: int = 4) -> list[int]:
    """Independent seeds for the simulator, the sensor, the camera and the odometry."""
    ss = np.random.SeedSequence(int(seed))
    return [int(s.generate_state(1)[0]) for s in ss.spawn(n)]


class SimRun:
    """The simulator as the run loop's source and sink: frames of the world state in, commands
    applied to the pymunk world out, the trial's end conditions checked in between.

    It also keeps the true samples (times, poses, velocities, commands) the metrics need;
    :meth:`result` turns them into a :class:`TrialResult` after the loop.
    """

    def __init__(self, cfg: RunConfig, layout: Layout | None = None) -> None:
        from omnilab.sim.world import RobotParams, World, WorldParams

        self.cfg = cfg
        self.layout = layout if layout is not None else cfg.layout.build()
        self.seed = cfg.seed
        seeds = seed_streams(self.seed)
        # The simulated base is the one the run file describes: its limits are the run's limits.
        self.world = World(self.layout, RobotParams().with_limits(cfg.limits),
                           WorldParams(dt=cfg.trial.physics_dt), seed=seeds[0])
        self.rng = np.random.default_rng(seeds[1])
        self.camera = self.sensor = self.odometry = None
        self.true_calibration = None
        n_lines, max_range = cfg.vision.n_lines, cfg.vision.max_range
        if cfg.trial.destination != "given":
            raise ParamsError(f"trial.destination {cfg.trial.destination}: the simulator's trials head for the "
                              "field's destination; the goal as the camera sees it is for `omnilab robot run`")
        if cfg.perception == "camera":
            from omnilab.sim.camera_presets import render_options
            from omnilab.sim.render import OmniCamera

            # the configuration has expanded its preset: the true camera and the noise are its fields
            self.true_calibration = cfg.true_camera()
            nz = cfg.noise
            options = render_options(nz.camera_preset, nz.image_noise, nz.blur_sigma, nz.lighting, seed=seeds[2])
            self.camera = OmniCamera(self.true_calibration, self.layout, options, n_lines=n_lines,
                                     max_range=max_range)
        elif cfg.noise.range_noise > 0 or cfg.noise.dropout > 0:
            from omnilab.sim.sensors import RangeSensor, RangeSensorParams

            self.sensor = RangeSensor(RangeSensorParams(n_lines=n_lines, max_range=max_range,
                                                        noise_std=cfg.noise.range_noise,
                                                        dropout=cfg.noise.dropout, latency=0.0))
        if cfg.trial.localisation == "odometry":
            from omnilab.sim.sensors import Odometry, OdometryParams

            self.odometry = Odometry(self.world, OdometryParams(
                count_noise=cfg.noise.odometry_count_noise, yaw_random_walk=cfg.noise.odometry_yaw_walk,
                seed=seeds[3]))
        self.destination = self.layout.field.destination
        self.start = self.world.pose.xy
        self.dt_control = 1.0 / cfg.timing.control_rate
        self.dt_frame = 1.0 / cfg.timing.camera_fps
        self.stall_ticks = int(round(cfg.trial.stall_time * cfg.timing.control_rate))
        self.pending: collections.deque[Frame] = collections.deque()
        self.frames_taken = 0
        self.next_frame_time = 0.0  # s, frames_taken * dt_frame: when the next frame is due
        self.frame: Frame | None = None
        self.tick = 0
        self.outcome: str | None = None
        self.times: list[float] = []
        self.poses: list[tuple[float, float, float]] = []
        self.vels: list[NDArray[np.float64]] = []  # (3,) each
        self.cmds: list[tuple[float, float, float]] = []

    # -- frames ----------------------------------------------------------------------------------

    def _capture(self) -> Any:
        if self.camera is not None:
            return self.camera.render(self.world.pose, self.world.time, self.rng,
                                      velocity_robot=np.asarray(self.world.velocity_robot, dtype=float)).image
        if self.sensor is not None:
            return self.sensor.measure(self.world, self.rng)
        return self.world.scan(self.cfg.vision.n_lines, self.cfg.vision.max_range)

    def _capture_due(self) -> None:
        """Capture the frame due by now (frame k is due at k / camera_fps s; it is taken at the
        first physics step at or after that; frames faster than physics steps are skipped)."""
        t = self.world.time
        if self.next_frame_time <= t + EPS:
            n = self.frames_taken
            self.pending.append(Frame(self._capture(), n, t, t + self.cfg.timing.latency))
            n += 1
            while n * self.dt_frame <= t + EPS:
                n += 1
            self.frames_taken = n
            self.next_frame_time = n * self.dt_frame

    def _sample(self, pose: Any) -> None:
        """Keep the samples of now: ``pose`` the world's (its Pose2, already read)."""
        self.times.append(self.world.time)
        self.poses.append((pose.x, pose.y, pose.theta))
        self.vels.append(self.world.velocity_world)

    # -- the run loop's source --------------------------------------------------------------------

    def next(self) -> Tick | None:
        """The tick at the world's current time, or None when the trial has ended."""
        world, trial = self.world, self.cfg.trial
        t, pose = world.time, world.pose
        self._sample(pose)
        dest = self.destination
        if np.hypot(pose.x - dest[0], pose.y - dest[1]) <= trial.goal_tolerance:
            return self._end("success")
        if t >= trial.time_limit - EPS:
            return self._end("timeout")
        if self.stall_ticks and self.tick >= self.stall_ticks:
            x0, y0, _ = self.poses[-1 - self.stall_ticks]
            if (pose.x - x0) ** 2 + (pose.y - y0) ** 2 < trial.stall_distance**2:
                return self._end("stuck")
        # Frames are captured at their times; the newest one whose latency has passed is planned on.
        self._capture_due()
        while self.pending and self.pending[0].usable_time <= t + EPS:
            self.frame = self.pending.popleft()
        if self.odometry is not None:
            believed = self.odometry.update(world)
            velocity = self.odometry.velocity_robot
        else:
            believed = pose
            velocity = world.velocity_robot
        goal = believed.to_local(dest[None, :])[0]
        return Tick(self.tick, t, self.frame, goal, velocity, self.dt_control, pose=believed, truth=pose)

    def _end(self, outcome: str) -> None:
        self.outcome = outcome
        self.cmds.append((0.0, 0.0, 0.0))
        return None

    # -- the run loop's sink ----------------------------------------------------------------------

    def apply(self, command: Command, tick: Tick) -> bool:
        """Hold ``command`` until the next control tick, checking every physics step for a touch,
        a boundary crossing and (when it could happen this period) arrival."""
        world, tol = self.world, self.cfg.trial.goal_tolerance
        self.cmds.append((command.vx, command.vy, command.omega))
        t_next = (self.tick + 1) * self.dt_control
        pose, dest = tick.truth, self.destination
        v = self.vels[-1]
        reach = tol + 2.0 * self.dt_control * max(self.cfg.speed, float(np.hypot(v[0], v[1])))
        near_goal = (pose.x - dest[0]) ** 2 + (pose.y - dest[1]) ** 2 <= reach**2
        outcome = None
        while world.time < t_next - EPS:
            world.step(command)
            if self.next_frame_time <= world.time + EPS:  # (the test of _capture_due, inline)
                self._capture_due()
            if world.touched:
                outcome = "contact"
                break
            if world.crossed_boundary:
                outcome = "boundary"
                break
            if near_goal:
                p = world.pose
                if (p.x - dest[0]) ** 2 + (p.y - dest[1]) ** 2 <= tol**2:
                    outcome = "success"
                    break
        self.tick += 1
        if outcome is None:
            return False
        self.outcome = outcome
        self._sample(world.pose)
        self.cmds.append((command.vx, command.vy, command.omega))
        return True

    # -- after the loop -----------------------------------------------------------------------------

    def result(self, method: str, wall_time: float) -> TrialResult:
        times, poses = np.asarray(self.times, dtype=float), np.asarray(self.poses, dtype=float)
        vels, cmds = np.asarray(self.vels, dtype=float), np.asarray(self.cmds, dtype=float)
        contacts = tuple(self.world.contacts)
        outcome = self.outcome or "timeout"
        metrics = trial_metrics(success=outcome == "success", times=times, poses=poses, v_world=vels,
                                start=self.start, destination=self.destination, max_speed=self.cfg.speed,
                                robot_size=float(self.world.robot.size),
                                obstacle_corners=self.layout.corners(),
                                contact_impulses=np.array([c.impulse for c in contacts], dtype=float))
        return TrialResult(seed=self.seed, method=method, perception=self.cfg.perception, outcome=outcome,
                           metrics=metrics, times=times, poses=poses, v_world=vels, commands=cmds,
                           contacts=contacts, layout=self.layout, config=self.cfg, wall_time=wall_time,
                           frames=self.frames_taken)


def run_trial(cfg: RunConfig | None = None, *, layout: Layout | None = None, planner: Planner | None = None,
              hooks: Sequence[Hook] = ()) -> TrialResult:
    """Run one trial of ``cfg`` (default: all defaults) and return its result.

    ``layout`` replaces the configuration's layout (its ``seed`` still seeds the noise);
    ``planner`` replaces the configured method's planner (a notebook's or a test's own);
    ``hooks`` see every tick (a Rerun logger, a recorder: :mod:`omnilab.loop`).
    """
    cfg = cfg or RunConfig()
    t0 = _time.perf_counter()
    sim = SimRun(cfg, layout)
    planner = planner if planner is not None else cfg.build_planner()
    vision = cfg.build_vision() if cfg.perception == "camera" else None
    pipeline = Pipeline(planner, vision)
    name = getattr(planner, "name", cfg.method)
    info = None  # what a run is, for hooks only: a batch's trials have none and skip it
    if hooks:
        info = RunInfo(source="sim", config=cfg.to_dict(), config_hash=config_hash(cfg), layout=sim.layout,
                       calibration=vision.cal if vision is not None else None, method=name)
    run_loop(sim, pipeline, sim, hooks, info)
    return sim.result(name, _time.perf_counter() - t0)


def run_methods(cfg: RunConfig, methods: Sequence[str], hooks_for: Any = None) -> dict[str, TrialResult]:
    """Every method on the same layout (the paper's Fig. 26). ``hooks_for(method)`` gives each
    trial its hooks (for example a Rerun logger under its own entity roots)."""
    layout = cfg.layout.build()
    return {m: run_trial(cfg.replace(method=m, planner=None), layout=layout,
                         hooks=hooks_for(m) if hooks_for is not None else ())
            for m in methods}


# -- trials as batch jobs ---------------------------------------------------------------------------


@dataclass(frozen=True)
class TrialJob:
    """One trial of a batch: its whole configuration by value (picklable) and the sweep point."""

    config: RunConfig
    tag: str = ""  # which sweep point or table this job belongs to

    @property
    def key(self) -> str:
        return f"{self.tag}|{self.config.method}|{self.config.perception}|{self.config.seed}"

    @functools.cached_property
    def config_hash(self) -> str:
        """The hash of the configuration but its seed (the seed is in the key): the trials of one
        table share it. Computed once a job (the batch checks it before sending the job, which
        then carries it to its worker)."""
        return config_hash(self.config.with_seed(0))


def trial_jobs(cfg: RunConfig, methods: Sequence[str], seeds: Sequence[int], tag: str = "") -> list[TrialJob]:
    """Every method on every seed (method-major order). The configuration's planner section is
    kept for its own method; the other methods take their packaged parameters."""
    out = []
    for m in methods:
        base = cfg if m == cfg.method else cfg.replace(method=m, planner=None)
        out.extend(TrialJob(base.with_seed(int(s)), tag) for s in seeds)
    return out


def trial_row(job: TrialJob, result: TrialResult) -> dict[str, Any]:
    """A finished trial as a plain row (what a batch appends to its results file)."""
    return {"key": job.key, "config_hash": job.config_hash, "status": "ok", "tag": job.tag,
            "seed": result.seed, "method": result.method, "perception": result.perception,
            "outcome": result.outcome, "metrics": dataclasses.asdict(result.metrics),
            "frames": result.frames, "wall_time": result.wall_time}


def error_row(job: TrialJob, exc: BaseException) -> dict[str, Any]:
    """A trial that raised, as a row: its message and where it came from."""
    return {"key": job.key, "config_hash": job.config_hash, "status": "error", "tag": job.tag,
            "seed": job.config.seed, "method": job.config.method, "perception": job.config.perception,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": "".join(traceback.format_exception(exc))[-2000:]}


def run_jobs_rows(jobs: Sequence[TrialJob]) -> Iterator[dict[str, Any]]:
    """Run ``jobs`` here, in order, yielding one row each as it finishes (so a batch keeps every
    finished trial of a chunk that is interrupted); a trial that raises becomes an error row and
    the others go on. Jobs that share a layout generate it once."""
    layouts: dict[tuple, Layout] = {}
    for job in jobs:
        try:
            spec = job.config.layout
            k = (spec.seed, spec.file, spec.rules)
            if k not in layouts:
                layouts[k] = spec.build()
            row = trial_row(job, run_trial(job.config, layout=layouts[k]))
        except Exception as exc:  # noqa: BLE001 - recorded, never lost
            row = error_row(job, exc)
        yield row


def metrics_of(row: dict[str, Any]) -> TrialMetrics:
    """The :class:`TrialMetrics` of an ok row."""
    return TrialMetrics(**row["metrics"])


def warm_trial_kernels() -> None:
    """Worker initializer for simulator trials (:func:`run_jobs_rows`): import
    the simulator and the paper's four methods and load their compiled kernels (from numba's
    cache) by running a 0.3 s exact trial of each, so a worker's first real trial runs at full
    speed."""
    from omnilab.planning.methods import PAPER_METHODS

    base = RunConfig().updated(time_limit=0.3)
    for name in PAPER_METHODS:
        run_trial(base.replace(method=name, planner=None).with_seed(0))
