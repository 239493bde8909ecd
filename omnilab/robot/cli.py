"""The ``omnilab base ...`` and ``omnilab robot ...`` commands (hooked into :mod:`omnilab.cli`).

    omnilab base emulate [--pty | --tcp PORT] [--faults drop=0.01,latency=0.02,...]   prints the port
    omnilab base jog --port URL --vx 0.2 --vy 0 --omega 0 --seconds 2                 drives, then stops
    omnilab base check --port URL                                                     the wiring check
    omnilab robot run --port URL --camera SOURCE [--config run.yaml] [--dry-run]      the avoidance run
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

STREAM_READY_TIMEOUT = 20.0  # s: how long robot run waits for its live stream's process to be ready


def _base_params(args: argparse.Namespace) -> Any:
    from omnilab.robot.base import BaseParams

    return BaseParams.load(args.params) if getattr(args, "params", None) else BaseParams()


def add_commands(subparsers: Any) -> None:
    """Add ``base`` (emulate, jog, check) and ``robot`` (run) to the ``omnilab`` parser."""
    base = subparsers.add_parser("base", help="the real base: emulate its controller, jog it, check its wiring",
                                 description="Talk to the omni base's motor controller over a serial port "
                                             "(any pyserial URL: /dev/ttyUSB0, /dev/pts/N, socket://127.0.0.1:PORT, "
                                             "loop://), or emulate that controller.")
    sub = base.add_subparsers(dest="base_command", required=True, metavar="ACTION", help="what to do with the base")

    p = sub.add_parser("emulate", help="an emulated controller on a pty or a local TCP port (prints the port)",
                       description="Run the emulated motor controller until Ctrl-C (or --seconds): it parses "
                                   "command frames, has a 0.3 s firmware watchdog, models the motors and sends "
                                   "encoder frames. Prints the port to give the driver.")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--pty", action="store_true", help="on a pseudo-terminal (the default)")
    g.add_argument("--tcp", type=int, metavar="PORT", help="on 127.0.0.1:PORT (0 = any free port)")
    p.add_argument("--faults", default="", metavar="SPEC",
                   help="seeded faults, e.g. drop=0.01,corrupt=0.001,garbage=0.1,latency=0.02,silent=5,"
                        "disconnect=8,stuck=1,stuck_after=2,seed=3 (times in s after start)")
    p.add_argument("--no-watchdog", action="store_true",
                   help="firmware without a watchdog (the motors keep the last command for ever)")
    p.add_argument("--seconds", type=float, default=None, metavar="S", help="stop after S s (default: Ctrl-C)")
    p.add_argument("--log", type=Path, default=None, metavar="CSV",
                   help="on exit, write every frame received: time.monotonic() s and the PWM of each channel")
    p.set_defaults(func=cmd_emulate)

    for name, help_ in (("jog", "drive at a body velocity for some seconds, then stop"),
                        ("check", "wiring check: spin each wheel alone, compare encoders with the kinematics")):
        p = sub.add_parser(name, help=help_, description=help_ + ". Lift the robot for the check.")
        p.add_argument("--port", required=True, metavar="URL", help="serial port or pyserial URL")
        p.add_argument("--params", type=Path, default=None, metavar="FILE",
                       help="BaseParams YAML/JSON (wiring, PWM scale, limits); default: the team's")
        if name == "jog":
            p.add_argument("--vx", type=float, default=0.0, metavar="M_S", help="forward speed m/s")
            p.add_argument("--vy", type=float, default=0.0, metavar="M_S", help="leftward speed m/s")
            p.add_argument("--omega", type=float, default=0.0, metavar="RAD_S", help="turn rate rad/s, CCW")
            p.add_argument("--seconds", type=float, default=1.0, metavar="S", help="how long (default 1)")
            p.set_defaults(func=cmd_jog)
        else:
            p.add_argument("--speed", type=float, default=3.0, metavar="RAD_S",
                           help="wheel speed of the test in rad/s (default %(default)s)")
            p.add_argument("--spin", type=float, default=0.8, metavar="S",
                           help="seconds each wheel spins (default %(default)s)")
            p.set_defaults(func=cmd_check)

    robot = subparsers.add_parser("robot", help="the avoidance run on the real robot",
                                  description="Runs on the real (or emulated) base with a camera.")
    rsub = robot.add_subparsers(dest="robot_command", required=True, metavar="ACTION", help="what to run")
    p = rsub.add_parser("run", help="the avoidance run: camera -> vision -> planner -> base",
                        description="The run loop with camera frames and the base's odometry as the source "
                                    "and the base driver as the sink. --dry-run computes and records every "
                                    "command but only sends stop frames (the motors stay off).")
    p.add_argument("--port", required=True, metavar="URL",
                   help="the base's serial port or pyserial URL; 'emulate': a simulated robot behind an "
                        "emulated controller on a pty (with --camera sim)")
    p.add_argument("--seed", type=int, default=3, help="with --port emulate: the layout (default %(default)s)")
    p.add_argument("--camera", required=True, metavar="SOURCE",
                   help="0 or /dev/video0 (USB), a video file, an image folder, aravis:[NAME] (GigE), "
                        "or sim (the simulator's camera over the emulator's world)")
    p.add_argument("--config", type=Path, default=None, metavar="RUN_YAML",
                   help="run file: method, speed, limits, vision, calibration (the robot camera's), "
                        "control rate, time limit (default: all defaults, camera perception)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a run-file field, e.g. --set speed=0.3 (repeatable)")
    p.add_argument("--params", type=Path, default=None, metavar="FILE", help="BaseParams YAML/JSON")
    p.add_argument("--goal", type=float, nargs=2, default=(4.2, 0.0), metavar=("X", "Y"),
                   help="goal in m in the start's robot frame (default 4.2 0: the challenge's destination)")
    p.add_argument("--seconds", type=float, default=None, metavar="S",
                   help="time limit in s (default: the run file's trial.time_limit)")
    p.add_argument("--dry-run", action="store_true", help="never move the motors")
    p.add_argument("--record", type=Path, default=None, metavar="FILE",
                   help="the recording of the run (.mcap: camera frames, every tick's odometry, decision and "
                        "what went on the wire; `omnilab info` / `omnilab replay` read it); default "
                        "out/robot_<UTC time>.mcap")
    p.add_argument("--no-record", action="store_true", help="do not record the run")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--rerun-connect", default=None, metavar="HOST:PORT",
                   help="stream the run live to the Rerun viewer listening at HOST:PORT (a laptop's `rerun`: 9876)")
    g.add_argument("--rerun-serve", type=int, default=None, metavar="PORT",
                   help="stream the run live from a Rerun server on this robot's PORT (the viewer connects to "
                        "rerun+http://ROBOT:PORT/proxy)")
    p.add_argument("--rerun-bind", default="0.0.0.0", metavar="IP",
                   help="with --rerun-serve: the address to listen on (default %(default)s; 127.0.0.1: this machine only)")
    p.add_argument("--rerun-rate", type=float, default=5.0, metavar="HZ",
                   help="the live stream's ticks at most HZ a second (default %(default)g; a tick whose stop "
                        "changes always goes)")
    p.add_argument("--rerun-image-rate", type=float, default=5.0, metavar="HZ",
                   help="the live stream's camera frames at most HZ a second (default %(default)g; the others are not sent)")
    p.set_defaults(func=cmd_robot_run)


def _wait_for_signal(seconds: float | None) -> None:
    done = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        done.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        done.wait(seconds)
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def cmd_emulate(args: argparse.Namespace) -> int:
    from omnilab.robot.emulator import ControllerParams, Emulator, Faults

    faults = Faults.parse(args.faults)
    em = Emulator(ControllerParams(firmware_watchdog=not args.no_watchdog), faults,
                  link="tcp" if args.tcp is not None else "pty", tcp_port=args.tcp or 0)
    port = em.start()
    print(f"port: {port}", flush=True)
    print(f"emulated controller running (firmware watchdog {'off' if args.no_watchdog else 'on'}"
          f"{', faults ' + args.faults if faults.any else ''}); Ctrl-C to stop", file=sys.stderr, flush=True)
    try:
        _wait_for_signal(args.seconds)
    finally:
        em.stop()
    rx = em.received()
    if args.log is not None:
        with open(args.log, "w") as f:
            f.write("monotonic_s," + ",".join(f"pwm{i}" for i in range(em.controller.fmt.n_wheels)) + ",stop\n")
            for r in rx:
                f.write(f"{em.clock.to_monotonic(r.time):.6f}," + ",".join(map(str, r.frame.pwm))
                        + f",{int(r.frame.is_stop)}\n")
    print(f"frames_received: {len(rx)}")
    print(f"crc_errors: {em.controller.parser.bad_crc}")
    print(f"watchdog_trips: {em.controller.watchdog_trips}")
    return 0


def cmd_jog(args: argparse.Namespace) -> int:
    from omnilab.robot.base import BaseDriver

    with BaseDriver(args.port, _base_params(args)) as driver:  # a BaseError: omnilab.cli's one-line error
        if not driver.command(args.vx, args.vy, args.omega):
            print(f"error: {driver.status().faults[-1].message}", file=sys.stderr)
            return 2
        t_start = time.monotonic()
        t_end = t_start + args.seconds
        gap = driver.params.command_timeout
        suspended = 0.0
        fault = None  # the fault that ended the jog (it may have cleared by the end)
        drove = False
        last = t_start
        while (now := time.monotonic()) < t_end:
            # the gap first: a process that stood still (SIGSTOP, a frozen machine) finds on waking
            # that the watchdogs stopped the base, and often a silent link too, which is its effect
            if now - last > gap:
                suspended = now - last
                break
            if fault := driver.status().fault:
                break
            driver.command(args.vx, args.vy, args.omega)
            st = driver.status()
            drove = drove or (st.driving and st.link == "ok")  # drive frames to a controller that answers
            last = now
            time.sleep(0.05)
        else:
            if time.monotonic() - last > gap + 0.05:  # stood still past the end of the jog
                suspended = time.monotonic() - last
        driver.stop()
        time.sleep(0.2)
        s = driver.status()
    print(s.line())
    print(f"odometry: x {s.pose.x:+.3f} m, y {s.pose.y:+.3f} m, theta {s.pose.theta:+.3f} rad")
    code = 0
    if suspended:
        early = max(t_end - (last + gap), 0.0)
        print(f"error: the jog ended {early:.1f} s early: the process stood still for {suspended:.2f} s "
              f"(suspended: SIGSTOP / Ctrl-Z?), so the watchdogs stopped the base command_timeout {gap} s "
              f"after its last command", file=sys.stderr)
        code = 1
    elif not drove:
        print(f"error: the base never drove: link {s.link}, {s.frames_received} encoder frames from the "
              f"controller (is it powered, is this its port?)", file=sys.stderr)
        code = 1
    fault = s.fault or fault
    if fault:
        print(f"fault: {fault}", file=sys.stderr)
        code = 1
    return code


def cmd_check(args: argparse.Namespace) -> int:
    from omnilab.robot.base import BaseDriver
    from omnilab.robot.check import wheel_check

    with BaseDriver(args.port, _base_params(args)) as driver:  # a BaseError: omnilab.cli's one-line error
        angles = driver.params.base.wheel_angles
        print("wiring check: lift the robot. Each wheel turns alone, positive = turning the body CCW seen from above.")
        for k, a in enumerate(angles):
            print(f"  wheel {k} sits at {float(a) * 57.29578:+.0f} deg from the front")
        check = wheel_check(driver, speed=args.speed, spin=args.spin)
        fault = driver.status().fault
    print(check.report())
    if fault:
        print(f"fault: {fault}", file=sys.stderr)
        return 1
    return 0 if check.ok else 1


def cmd_robot_run(args: argparse.Namespace) -> int:
    import datetime

    if args.no_record:
        args.record = None
    elif args.record is None:
        args.record = Path("out") / f"robot_{datetime.datetime.now(datetime.UTC):%Y%m%d_%H%M%S}.mcap"
    return _robot_run(args)


class _Signals:
    """SIGINT and SIGTERM while ``robot run`` starts and runs: noted, never raised (a Ctrl-C while
    the kernels load must not land in one as a traceback); once a driver is known, the signal
    stops the base at once (stop frames, port closed) and the run loop ends at its next tick."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.driver: Any = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(sig) != signal.SIG_IGN:
                self._old[sig] = signal.signal(sig, self._on)
        return self

    def _on(self, signum: int, frame: Any) -> None:
        self.signum = self.signum or signum
        d = self.driver
        if d is not None and not d.closed:
            d.signalled = signum
            d.close()

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)

    @property
    def status(self) -> int:
        """The exit status a shell expects after the signal (130, 143)."""
        return 128 + int(self.signum or 0)

    def say(self) -> int:
        print(f"interrupted during start-up ({signal.Signals(self.signum).name}): nothing was driven",
              file=sys.stderr)
        return self.status


def _robot_run(args: argparse.Namespace) -> int:
    """``omnilab robot run``; ``--port emulate --camera sim`` runs it on the emulated robot
    (layout ``--seed``)."""
    with _Signals() as sig:
        return _robot_run_guarded(args, sig)


def _robot_run_guarded(args: argparse.Namespace, sig: _Signals) -> int:
    from omnilab.recording.cli import recorder_hooks, report_recording
    from omnilab.robot.base import BaseDriver, BaseParams
    from omnilab.robot.camera import CameraError, CameraParams, open_camera
    from omnilab.robot.run import emulated_robot, robot_pipeline, run_robot
    from omnilab.runfile import load_run_config

    cfg = load_run_config(args.config, args.set or (), base={"perception": "camera"})
    params = BaseParams.load(args.params) if args.params else None
    pipeline = robot_pipeline(cfg)
    pipeline.warm_up()  # the kernels load (or compile) before the base's port opens
    if sig.signum:
        return sig.say()
    robot = None
    if args.port == "emulate":
        from omnilab.sim.field import generate_layout

        if args.camera != "sim":
            print("error: --port emulate drives a simulated robot: use --camera sim", file=sys.stderr)
            return 2
        robot = emulated_robot(generate_layout(args.seed), base_params=params, dry_run=args.dry_run, cfg=cfg)
        driver, camera, goal = robot.driver, robot.camera, robot.goal_start
        sig.driver = driver
        print(f"emulated robot on {robot.emulator.port}, layout {args.seed}")
    else:
        if args.camera == "sim":
            print("error: --camera sim needs --port emulate", file=sys.stderr)
            return 2
        driver = BaseDriver(args.port, params or BaseParams(), dry_run=args.dry_run)
        sig.driver = driver
        try:
            camera = open_camera(args.camera, CameraParams(), driver.clock)
        except CameraError as exc:
            driver.close()
            print(f"error: {exc}", file=sys.stderr)
            return 2
        goal = args.goal
    if sig.signum:
        camera.close()
        (robot or driver).close()
        return sig.say()
    try:
        if args.seconds is not None:
            cfg = cfg.updated(time_limit=args.seconds)
        hooks = recorder_hooks(args, time_base="wall")  # log times on the wall clock
        stream = None
        if args.rerun_connect is not None or args.rerun_serve is not None:
            from omnilab.viz.stream import LiveStream

            stream = LiveStream(connect=args.rerun_connect, serve=args.rerun_serve, bind=args.rerun_bind,
                                rate=args.rerun_rate, image_rate=args.rerun_image_rate,
                                layout=robot.layout if robot is not None else None, vision=pipeline.vision)
            print(f"live stream: {stream.uri}", flush=True)
            hooks.append(stream)
            # the stream's process imports Rerun (seconds on a busy robot computer): the run waits for
            # it, so that its start reaches the viewer, but not for ever
            if not stream.wait_ready(STREAM_READY_TIMEOUT, lambda: sig.signum is not None):
                if sig.signum:
                    print(stream.close())
                    return sig.say()
                print(f"live stream: not ready after {STREAM_READY_TIMEOUT:g} s; the run goes on, its ticks "
                      "dropped until it is", file=sys.stderr, flush=True)

        def say(text: str) -> None:  # the first stop of each kind, when it happens
            print(f"stop: {text}", file=sys.stderr, flush=True)

        result = run_robot(driver, camera, goal, cfg, hooks=hooks,
                           truth=robot.true_pose if robot is not None else None, pipeline=pipeline,
                           layout=robot.layout if robot is not None else None, say=say)
        report_recording(hooks)
        if stream is not None:
            print(stream.close())
    finally:
        camera.close()
        if robot is not None:
            robot.close()
        else:
            driver.close()
    status = driver.status()  # after close: the stop frames are sent and the link reads "closed"
    print(status.line())
    print(f"base sender: {driver.scheduling}")  # real-time, or why not (once)
    print(f"outcome: {result.outcome}")
    print(f"ticks: {result.summary.ticks}")
    print(f"frames: {result.summary.frames}")
    print("stops: " + (", ".join(f"{k} {n}" for k, n in sorted(result.stops.items(), key=lambda kv: -kv[1]))
                       or "none"))
    faults = [f for f in result.faults if f.kind != "silent" or "restored" not in f.message]
    for f in faults:
        print(f"fault: {f.kind} at {f.time:.2f} s: {f.message}")
    print(f"odometry_gaps: {status.encoder_gaps} ({status.encoder_estimated} encoder frames estimated)")
    if len(result.odometry):
        print(f"odometry_final: {result.odometry[-1, 1]:+.3f} {result.odometry[-1, 2]:+.3f} m")
    if len(result.truth):
        print(f"true_final: {result.truth[-1, 1]:+.3f} {result.truth[-1, 2]:+.3f} m")
    code = result.exit_status
    if code is None:
        code = 0 if result.outcome == "success" or (args.dry_run and result.outcome == "timeout") else 1
    if result.camera_stuck:
        # a thread inside the camera's driver cannot be joined; at the interpreter's exit the C++
        # runtime would abort on it ("terminate called without an active exception", SIGABRT). The
        # base is stopped and the recording closed: end here, with the run's status.
        print("note: the camera's read never returned; the process ends without waiting for it", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code
