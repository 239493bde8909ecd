"""The FIRA avoidance challenge in closed loop: one trial, and many trials in parallel.

A trial (the paper's section 4): eight boxes placed at random (from a seed), the robot starts at
the blue end facing +x and must reach the destination without touching a box or crossing a red
boundary line. It ends when the robot is within ``goal_tolerance`` of the destination (success),
touches anything (``World.contacts``), crosses a boundary line, is stuck (moved less than
``stall_distance`` in the last ``stall_time`` s: trapped in a local minimum or rocking in place;
this saves simulating the rest of a trial that has failed in all but name; ``stall_time = 0``
turns it off), or runs out of time.

The trial only supplies frames and applies commands; the per-frame work is the
:class:`~omnilab.pipeline.Pipeline` that also runs on recorded runs and on the robot.
Perception modes:

- ``exact``: the simulator's ray-cast scan (optionally with range noise and dropouts).
- ``camera``: the synthetic omni camera renders each camera frame, the vision stage turns it into
  scan lines through the calibration: the whole pipeline as on the robot.

The goal direction comes from where the robot believes it is: the true pose by default
(``localisation = "true"``; the paper does not say how its robot localised), or dead reckoning
from the wheel encoders and the IMU (``"odometry"``, :class:`omnilab.sim.sensors.Odometry`).

Timing is explicit: camera frames are captured at ``camera_fps``, each becomes usable
``latency`` s after capture (capture-to-command), the planner runs at ``control_rate`` on the
newest usable frame (vision runs once per frame), and the base holds each command until the next.

Reproducibility: a trial is a pure function of (seed, method, perception, params). The layout
comes from ``generate_layout(seed)`` (so every method meets the same layouts), the simulator,
the sensor and the camera noise from independent streams spawned by
``numpy.random.SeedSequence(seed)``; nothing depends on the process or on other trials.
Parallel runs sort their results by job order, so they do not depend on the number of workers.
"""

from __future__ import annotations

import collections
import dataclasses
import signal
import time as _time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from omnilab.calibration import Calibration, load_calibration
from omnilab.params import Params, ParamsError, check_nonnegative, check_positive, check_range
from omnilab.pipeline import Pipeline, PipelineResult
from omnilab.planning.base import STOP, Command, Planner, PlanResult, VelocityLimits, limit_command
from omnilab.sim.field import Layout, LayoutRules, generate_layout
from omnilab.sim.metrics import TrialMetrics, trial_metrics

PERCEPTIONS = ("exact", "camera")
OUTCOMES = ("success", "contact", "boundary", "stuck", "timeout")


@dataclass(frozen=True)
class TrialParams(Params):
    """How one trial is run (the method's own parameters live in data/methods/<name>.yaml)."""

    time_limit: float = 60.0  # s, simulated time before the trial is called a timeout
    goal_tolerance: float = 0.15  # m, robot centre to destination for success
    stall_time: float = 15.0  # s, "stuck" when it moved less than stall_distance in this long; 0 = off
    stall_distance: float = 0.10  # m, net displacement over stall_time below which it is stuck
    max_speed: float = 0.25  # m/s, translational speed limit given to the planner (paper: 0.25)
    cruise_speed: float | None = None  # m/s, sets every method's own `speed`; None = its YAML's
    max_omega: float = 2.0  # rad/s, yaw-rate limit given to the planner
    control_rate: float = 20.0  # Hz, planner and command rate (the team: 10-50 Hz)
    camera_fps: float = 15.0  # Hz, frame (scan) rate of the camera or range sensor (team: 15)
    latency: float = 0.0  # s, from frame capture to the command computed from it
    n_lines: int = 120  # scan lines (3 degrees apart)
    max_range: float = 4.0  # m, farthest floor distance a scan reports
    range_noise: float = 0.0  # m, std of Gaussian range noise (exact mode)
    dropout: float = 0.0  # 1, probability that a scan line reports nothing (exact mode)
    image_noise: float = 0.0  # grey levels, std of pixel noise (camera mode)
    blur_sigma: float = 0.0  # px, Gaussian blur of the rendered image (camera mode)
    lighting: float = 0.0  # 1, relative amplitude of uneven lighting (camera mode)
    camera_preset: Literal["clean", "realistic"] = "clean"  # synthetic camera (omnilab.sim.camera_presets)
    physics_dt: float = 0.01  # s, the simulator's fixed step (0.005..0.01)
    localisation: Literal["true", "odometry"] = "true"  # where the robot believes it is (goal direction)
    odometry_count_noise: float = 0.0  # counts, std of encoder count noise per control period
    odometry_yaw_walk: float = 0.0  # rad/sqrt(s), IMU yaw random walk
    calibration: Calibration | None = None  # what vision believes; None = the camera's true one
    camera_calibration: Calibration | None = None  # the simulated camera's truth; None = default
    layout_rules: LayoutRules = field(default_factory=LayoutRules)  # how obstacles are placed

    def __post_init__(self) -> None:
        for name in ("time_limit", "goal_tolerance", "max_speed", "max_omega", "control_rate",
                     "camera_fps", "max_range"):
            check_positive(name, getattr(self, name))
        if self.cruise_speed is not None:
            check_positive("cruise_speed", self.cruise_speed)
        if self.camera_preset not in ("clean", "realistic"):
            raise ParamsError(f"camera_preset must be 'clean' or 'realistic', got {self.camera_preset!r}")
        if self.localisation not in ("true", "odometry"):
            raise ParamsError(f"localisation must be 'true' or 'odometry', got {self.localisation!r}")
        for name in ("latency", "range_noise", "image_noise", "blur_sigma", "stall_time", "stall_distance",
                     "odometry_count_noise", "odometry_yaw_walk"):
            check_nonnegative(name, getattr(self, name))
        check_range("dropout", self.dropout, 0.0, 1.0)
        check_range("physics_dt", self.physics_dt, 0.001, 0.02)
        check_range("lighting", self.lighting, 0.0, 0.8)
        if self.n_lines < 4:
            raise ParamsError(f"n_lines must be >= 4, got {self.n_lines}")

    @property
    def limits(self) -> VelocityLimits:
        return VelocityLimits(max_speed=self.max_speed, max_omega=self.max_omega)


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
    params: TrialParams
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


@dataclass(frozen=True, eq=False)
class TrialStep:
    """What the trial hands to a logger at every control tick."""

    index: int
    time: float  # s
    pose: Any  # Pose2, true
    result: PipelineResult | None  # None while no frame is usable yet
    image: NDArray[np.uint8] | None  # (H, W, 3) BGR frame planned on, camera mode, new frames only
    new_frame: bool
    trajectory: NDArray[np.float64]  # (k, 2) world path so far


def _seed_streams(seed: int, n: int = 4) -> list[int]:
    ss = np.random.SeedSequence(int(seed))
    return [int(s.generate_state(1)[0]) for s in ss.spawn(n)]


class GoStraight:
    """The trivial baseline: translate straight at the goal at full speed, seeing nothing.

    Not one of the paper's methods: a lower bound, and the robot the tests drive into a box.
    """

    name = "straight"

    def __init__(self, limits: VelocityLimits | None = None) -> None:
        self.limits = limits or VelocityLimits()

    def reset(self) -> None:
        """Nothing to forget."""

    def step(self, scan: Any, goal_robot: NDArray[np.float64], velocity_robot: NDArray[np.float64],
             dt: float) -> PlanResult:
        g = np.asarray(goal_robot, dtype=float)
        d = float(np.hypot(g[0], g[1]))
        v = g / d * self.limits.max_speed if d > 0 else np.zeros(2)
        return PlanResult(limit_command(np.array([v[0], v[1], 0.0]), self.limits))


def make_trial_planner(method: str | Planner, params: TrialParams) -> Planner:
    """A planner by name (``spa``, ``dwa_apf``, ``apf``, ``dwa``, or the ``straight`` baseline)
    limited by ``params``; a Planner instance is used as it is."""
    if not isinstance(method, str):
        return method
    if method == "straight":
        return GoStraight(params.limits)
    from omnilab.planning.methods import build_planner, load_method_params

    method_params = load_method_params(method)
    if params.cruise_speed is not None:
        method_params = with_speed(method_params, params.cruise_speed)
    return build_planner(method, method_params, params.limits)


def with_speed(p: Params, speed: float) -> Params:
    """``p`` with every field named ``speed`` (m/s, a method's cruise speed), in nested parameter
    sets too, set to ``speed``."""
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(p):
        value = getattr(p, f.name)
        if f.name == "speed" and isinstance(value, float):
            changes[f.name] = float(speed)
        elif isinstance(value, Params):
            changes[f.name] = with_speed(value, speed)
    return p.replace(**changes)


def _vision_stage(params: TrialParams, true_cal: Calibration) -> Any:
    from omnilab.health import HealthParams
    from omnilab.vision import Vision, VisionParams

    vp = VisionParams(n_lines=params.n_lines, max_range=params.max_range)
    if params.camera_preset == "realistic":
        # what `omnilab camera setup` makes of the realistic camera (rim, centre, self-mask)
        from omnilab.sim.camera_presets import realistic_vision_calibration, realistic_vision_params

        cal = params.calibration or realistic_vision_calibration(params.camera_calibration)
        return Vision(cal, realistic_vision_params(vp))
    if params.image_noise == 0:  # a noiseless synthetic camera repeats its frame while the robot stands
        vp = vp.replace(health=HealthParams(frozen_frames=0))
    return Vision(params.calibration or true_cal, vp)


class _FrameSource:
    """Captures frames of the current world state: a Scan (exact) or a BGR image (camera)."""

    def __init__(self, perception: str, layout: Layout, params: TrialParams, seeds: list[int]) -> None:
        self.perception = perception
        self.params = params
        self.rng = np.random.default_rng(seeds[1])
        self.camera = None
        self.sensor = None
        if perception == "camera":
            from omnilab.sim.render import OmniCamera, RenderOptions

            self.true_cal = params.camera_calibration or load_calibration()
            options = RenderOptions(noise_std=params.image_noise, blur_sigma=params.blur_sigma,
                                    lighting=params.lighting, seed=seeds[2])
            if params.camera_preset == "realistic":
                from omnilab.sim.camera_presets import realistic_calibration, realistic_options

                self.true_cal = realistic_calibration(params.camera_calibration)
                options = realistic_options(seed=seeds[2])
            self.camera = OmniCamera(self.true_cal, layout, options, n_lines=params.n_lines,
                                     max_range=params.max_range)
        elif params.range_noise > 0 or params.dropout > 0:
            from omnilab.sim.sensors import RangeSensor, RangeSensorParams

            self.sensor = RangeSensor(RangeSensorParams(n_lines=params.n_lines, max_range=params.max_range,
                                                        noise_std=params.range_noise,
                                                        dropout=params.dropout, latency=0.0))

    def capture(self, world: Any) -> Any:
        if self.camera is not None:
            return self.camera.render(world.pose, world.time, self.rng,
                                      velocity_robot=np.asarray(world.velocity_robot, dtype=float)).image
        if self.sensor is not None:
            return self.sensor.measure(world, self.rng)
        return world.scan(self.params.n_lines, self.params.max_range)


def run_trial(layout_or_seed: Layout | int, method: str | Planner = "spa",
              perception: Literal["exact", "camera"] = "exact", params: TrialParams | None = None,
              rec: Any = None, *, on_step: Callable[[TrialStep], None] | None = None,
              log_image_every: int = 1, log_suffix: str = "") -> TrialResult:
    """Run one trial (see the module docstring) and return its result.

    ``layout_or_seed``: a Layout, or a seed for ``generate_layout(seed, params.layout_rules)``
    (the seed also seeds the simulator and the sensors). ``method``: a method name or a Planner.
    ``rec``: an optional Rerun recording; every control tick is then logged through
    :mod:`omnilab.viz.challenge` (camera images every ``log_image_every``-th frame).
    ``log_suffix`` (e.g. ``"_spa"``) puts the trial under its own entity roots (``field_spa/...``).
    ``on_step``: an optional callback given a :class:`TrialStep` at every control tick.
    """
    from omnilab.sim.world import World, WorldParams

    params = params or TrialParams()
    if perception not in PERCEPTIONS:
        raise ValueError(f"perception must be one of {PERCEPTIONS}, got {perception!r}")
    if isinstance(layout_or_seed, Layout):
        layout = layout_or_seed
        seed = int(layout.seed) if layout.seed is not None else 0
    else:
        seed = int(layout_or_seed)
        layout = generate_layout(seed, params.layout_rules)
    seeds = _seed_streams(seed)
    t_wall = _time.perf_counter()
    planner = make_trial_planner(method, params)
    planner.reset()
    source = _FrameSource(perception, layout, params, seeds)
    vision = _vision_stage(params, source.true_cal) if perception == "camera" else None
    pipeline = Pipeline(planner, vision)
    world = World(layout, params=WorldParams(dt=params.physics_dt), seed=seeds[0])
    fs = layout.field
    destination = fs.destination
    start = world.pose.xy
    odometry = None
    if params.localisation == "odometry":
        from omnilab.sim.sensors import Odometry, OdometryParams

        odometry = Odometry(world, OdometryParams(count_noise=params.odometry_count_noise,
                                                  yaw_random_walk=params.odometry_yaw_walk, seed=seeds[3]))
    logger = None
    if rec is not None:
        from omnilab.viz.challenge import TrialLogger

        logger = TrialLogger(rec, layout, method=getattr(planner, "name", str(method)),
                             suffix=log_suffix, image_every=log_image_every,
                             cal=vision.cal if vision is not None else None)

    dt_c, dt_f = 1.0 / params.control_rate, 1.0 / params.camera_fps
    eps = 1e-9
    tol2 = params.goal_tolerance**2
    stall_ticks = int(round(params.stall_time * params.control_rate))
    pending: collections.deque = collections.deque()  # (ready time, source, capture time, index)
    n_frames = 0

    def capture_due(n: int) -> int:
        """Capture the frame due by now (frame k is due at k / camera_fps s; it is taken at the
        first physics step at or after that); returns the count of frames taken."""
        if n * dt_f <= world.time + eps:
            t_cap = world.time
            pending.append((t_cap + params.latency, source.capture(world), t_cap, n))
            n += 1
            while n * dt_f <= world.time + eps:  # frames faster than physics steps are skipped
                n += 1
        return n

    frame = None  # the newest usable frame
    planned_frame = -1
    last_scan = None
    command: Command = STOP
    times, poses, vels, cmds = [], [], [], []
    outcome = "timeout"
    tick = 0
    while True:
        t = world.time
        pose = world.pose
        times.append(t)
        poses.append((pose.x, pose.y, pose.theta))
        vels.append(tuple(world.velocity_world))
        if np.hypot(pose.x - destination[0], pose.y - destination[1]) <= params.goal_tolerance:
            outcome = "success"
            cmds.append((0.0, 0.0, 0.0))
            break
        if t >= params.time_limit - eps:
            cmds.append((0.0, 0.0, 0.0))
            break
        if stall_ticks and tick >= stall_ticks:
            x0, y0, _ = poses[-1 - stall_ticks]
            if (pose.x - x0) ** 2 + (pose.y - y0) ** 2 < params.stall_distance**2:
                outcome = "stuck"
                cmds.append((0.0, 0.0, 0.0))
                break
        # Frames are captured at their times (below, between physics steps); the newest one whose
        # latency has passed is planned on.
        n_frames = capture_due(n_frames)
        while pending and pending[0][0] <= t + eps:
            frame = pending.popleft()
        result = None
        new_frame = frame is not None and frame[3] != planned_frame
        if frame is not None:
            src = frame[1] if new_frame else last_scan
            believed = pose if odometry is None else odometry.update(world)
            goal_robot = believed.to_local(destination[None, :])[0]
            result = pipeline.step(src, goal_robot, np.asarray(world.velocity_robot, dtype=float),
                                   dt_c, time=frame[2])
            last_scan, planned_frame = result.scan, frame[3]
            command = result.command
        cmds.append((command.vx, command.vy, command.omega))
        if on_step is not None or logger is not None:
            step = TrialStep(tick, t, pose, result,
                             frame[1] if (new_frame and perception == "camera") else None,
                             new_frame, np.asarray(poses)[:, :2])
            if logger is not None:
                logger.log_step(step)
            if on_step is not None:
                on_step(step)
        # Hold the command until the next control tick, checking every physics step for a touch,
        # a boundary crossing, and (when it could happen this period) arrival.
        t_next = (tick + 1) * dt_c
        reach = params.goal_tolerance + 2.0 * dt_c * max(params.max_speed, float(np.hypot(*vels[-1][:2])))
        near_goal = (pose.x - destination[0]) ** 2 + (pose.y - destination[1]) ** 2 <= reach**2
        while world.time < t_next - eps:
            world.step(command)
            n_frames = capture_due(n_frames)
            if world.contacts:
                outcome = "contact"
                break
            if world.crossed_boundary:
                outcome = "boundary"
                break
            if near_goal:
                p = world.pose
                if (p.x - destination[0]) ** 2 + (p.y - destination[1]) ** 2 <= tol2:
                    outcome = "success"
                    break
        if outcome != "timeout":
            pose = world.pose
            times.append(world.time)
            poses.append((pose.x, pose.y, pose.theta))
            vels.append(tuple(world.velocity_world))
            cmds.append((command.vx, command.vy, command.omega))
            break
        tick += 1
    times_a, poses_a = np.asarray(times, dtype=float), np.asarray(poses, dtype=float)
    vels_a, cmds_a = np.asarray(vels, dtype=float), np.asarray(cmds, dtype=float)
    contacts = tuple(world.contacts)
    metrics = trial_metrics(success=outcome == "success", times=times_a, poses=poses_a, v_world=vels_a,
                            start=start, destination=destination, max_speed=params.max_speed,
                            robot_size=_robot_size(world), obstacle_corners=layout.corners(),
                            contact_impulses=np.array([c.impulse for c in contacts], dtype=float))
    result = TrialResult(seed=seed, method=getattr(planner, "name", str(method)), perception=perception,
                         outcome=outcome, metrics=metrics, times=times_a, poses=poses_a, v_world=vels_a,
                         commands=cmds_a, contacts=contacts, layout=layout, params=params,
                         wall_time=_time.perf_counter() - t_wall, frames=n_frames)
    if logger is not None:
        logger.log_result(result)
    return result


def _robot_size(world: Any) -> float:
    return float(world.robot.size)


def run_methods(layout_or_seed: Layout | int, methods: Sequence[str], perception: str = "exact",
                params: TrialParams | None = None, rec: Any = None) -> dict[str, TrialResult]:
    """Every method on the same layout (the paper's Fig. 26), each logged under ``*_<method>``."""
    params = params or TrialParams()
    layout = (layout_or_seed if isinstance(layout_or_seed, Layout)
              else generate_layout(int(layout_or_seed), params.layout_rules))
    return {m: run_trial(layout, m, perception, params, rec, log_suffix=f"_{m}")  # type: ignore[arg-type]
            for m in methods}


# ---------------------------------------------------------------------------------------------
# Many trials: local processes or a Dask cluster


@dataclass(frozen=True)
class TrialJob:
    """One trial to run: what :func:`run_trial` needs, by value (picklable)."""

    seed: int
    method: str
    perception: str = "exact"
    params: TrialParams = field(default_factory=TrialParams)
    tag: str = ""  # which sweep point or table this job belongs to


def run_job(job: TrialJob, layout: Layout | None = None) -> TrialResult:
    """Run one job (on ``layout`` when given: it must be ``generate_layout(job.seed, ...)``)."""
    src = layout if layout is not None else job.seed
    return run_trial(src, job.method, job.perception, job.params)  # type: ignore[arg-type]


def run_job_group(jobs: Sequence[TrialJob]) -> list[TrialResult]:
    """Run jobs that share a seed and layout rules, generating the layout once (what a worker
    executes: placing eight boxes by rejection sampling costs about as much as a short trial)."""
    layout = generate_layout(jobs[0].seed, jobs[0].params.layout_rules)
    return [run_job(j, layout) for j in jobs]


def _groups(jobs: Sequence[TrialJob]) -> list[list[int]]:
    """Job indices grouped by (seed, layout rules), in first-appearance order."""
    out: dict[tuple, list[int]] = {}
    for i, j in enumerate(jobs):
        out.setdefault((j.seed, j.params.layout_rules), []).append(i)
    return list(out.values())


@dataclass(frozen=True, eq=False)
class TrialBatch:
    """Finished trials in job order: ``jobs[i]`` produced ``results[i]``. ``interrupted`` when
    Ctrl-C stopped the run early (then only the finished trials are here, of ``requested``)."""

    jobs: tuple[TrialJob, ...]
    results: tuple[TrialResult, ...]
    interrupted: bool = False
    wall_time: float = 0.0  # s
    requested: int = 0  # jobs asked for

    def by_tag(self, tag: str) -> tuple[TrialResult, ...]:
        """The results of one sweep point."""
        return tuple(r for j, r in zip(self.jobs, self.results) if j.tag == tag)


def _progress(total: int, show: bool | None, desc: str) -> Any:
    from tqdm.auto import tqdm

    disable = (total < 8) if show is None else not show
    return tqdm(total=total, desc=desc, unit="trial", disable=disable, smoothing=0.1)


def run_jobs(jobs: Iterable[TrialJob], workers: int | None = None, scheduler_address: str | None = None,
             progress: bool | None = None, desc: str = "trials") -> TrialBatch:
    """Run ``jobs`` in parallel and return their results in job order.

    ``workers``: local processes (None = all cores, 1 = in this process, no pool).
    ``scheduler_address``: run on that Dask cluster instead (``distributed`` needed).
    A tqdm bar shows progress (``progress`` None = only for 8 jobs or more). Ctrl-C stops the
    run: pending trials are cancelled and the finished ones are returned (``interrupted``).
    """
    jobs = tuple(jobs)
    t0 = _time.perf_counter()
    done: dict[int, TrialResult] = {}
    interrupted = False
    bar = _progress(len(jobs), progress, desc)
    try:
        if scheduler_address is not None:
            interrupted = _run_dask(jobs, scheduler_address, done, bar)
        elif workers == 1 or len(jobs) <= 1:
            try:
                for group in _groups(jobs):
                    for i, r in zip(group, run_job_group([jobs[i] for i in group])):
                        done[i] = r
                    bar.update(len(group))
            except KeyboardInterrupt:
                interrupted = True
        else:
            interrupted = _run_pool(jobs, workers, done, bar)
    finally:
        bar.close()
    results = tuple(done[i] for i in sorted(done))
    kept = tuple(jobs[i] for i in sorted(done))
    return TrialBatch(kept, results, interrupted, _time.perf_counter() - t0, len(jobs))


def _ignore_sigint() -> None:
    """Worker initializer: Ctrl-C is the parent's to handle (it keeps the finished trials)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_pool(jobs: Sequence[TrialJob], workers: int | None, done: dict[int, TrialResult], bar: Any) -> bool:
    ex = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint)
    futures: dict[Future, list[int]] = {}
    try:
        for group in _groups(jobs):
            futures[ex.submit(run_job_group, [jobs[i] for i in group])] = group
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                _keep(done, futures[f], f.result())
                bar.update(len(futures[f]))
    except KeyboardInterrupt:
        for f, group in futures.items():
            if f.done() and not f.cancelled() and f.exception() is None:
                _keep(done, group, f.result())
        ex.shutdown(wait=False, cancel_futures=True)
        processes = getattr(ex, "_processes", None) or {}
        for proc in list(processes.values()):
            proc.terminate()  # the trials still running are abandoned, not waited for
        return True
    ex.shutdown(wait=True)
    return False


def _keep(done: dict[int, TrialResult], group: Sequence[int], results: Sequence[TrialResult]) -> None:
    for i, r in zip(group, results):
        done[i] = r


def _run_dask(jobs: Sequence[TrialJob], address: str, done: dict[int, TrialResult], bar: Any) -> bool:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # pragma: no cover - the optional extra
        raise RuntimeError("a Dask scheduler was given but 'distributed' is not installed: "
                           "pip install 'omnilab[dask]'") from exc
    groups = _groups(jobs)
    with Client(address, timeout="20s") as client:
        futures = client.map(run_job_group, [[jobs[i] for i in g] for g in groups], pure=False)
        index = {f.key: g for f, g in zip(futures, groups)}
        try:
            for f in as_completed(futures):
                _keep(done, index[f.key], f.result())
                bar.update(len(index[f.key]))
        except KeyboardInterrupt:
            client.cancel([f for f in futures if not f.done()])
            for f in futures:
                if f.status == "finished":
                    _keep(done, index[f.key], f.result())
            return True
    return False


def trial_jobs(methods: Sequence[str], seeds: Sequence[int], perception: str = "exact",
               params: TrialParams | None = None, tag: str = "") -> list[TrialJob]:
    """Every method on every seed (method-major order)."""
    params = params or TrialParams()
    return [TrialJob(int(s), m, perception, params, tag) for m in methods for s in seeds]


def sweep_jobs(points: Sequence[tuple[str, TrialParams]], methods: Sequence[str], seeds: Sequence[int],
               perception: str = "exact") -> list[TrialJob]:
    """A sweep: a list of (label, parameter set), every method on the same seeds at each point."""
    out: list[TrialJob] = []
    for label, p in points:
        out.extend(trial_jobs(methods, seeds, perception, p, tag=label))
    return out


def speed_sweep(speeds: Sequence[float] = (0.25, 0.5, 0.75, 1.0), base: TrialParams | None = None
                ) -> list[tuple[str, TrialParams]]:
    """Sweep points over the speed (m/s): the limit and every method's cruise speed."""
    base = base or TrialParams()
    return [(f"speed={v:g}", base.replace(max_speed=float(v), cruise_speed=float(v))) for v in speeds]


def timing_sweep(fps: Sequence[float] = (5.0, 10.0, 15.0, 30.0), latencies: Sequence[float] = (0.0, 0.1, 0.2),
                 base: TrialParams | None = None) -> list[tuple[str, TrialParams]]:
    """Sweep points over camera frame rate (Hz) x capture-to-command latency (s)."""
    base = base or TrialParams()
    return [(f"fps={f:g},latency={lat:g}", base.replace(camera_fps=float(f), latency=float(lat)))
            for f in fps for lat in latencies]


def noise_sweep(noise: Sequence[float] = (0.0, 0.02, 0.05, 0.1), base: TrialParams | None = None
                ) -> list[tuple[str, TrialParams]]:
    """Sweep points over range noise std (m) of the exact sensor."""
    base = base or TrialParams()
    return [(f"noise={s:g}", base.replace(range_noise=float(s))) for s in noise]
