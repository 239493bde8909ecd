"""The driver of the real base: body-velocity commands in, serial frames out, encoders back.

One :class:`BaseDriver` owns one serial port (any URL :func:`serial.serial_for_url` accepts:
``/dev/ttyUSB0``, a pty path such as ``/dev/pts/5``, ``socket://127.0.0.1:PORT``, ``loop://``)
and two threads:

- the **sender** sends one command frame every ``1 / send_rate`` s (50 Hz by default): the
  newest body-velocity command, turned into wheel speeds by the inverse kinematics
  (:mod:`omnilab.robot.kinematics`), then into PWM counts per controller channel (a scale and a
  dead-band offset per channel, the channel's sign and which wheel it drives: wiring differs
  between robots). When a wheel would need more than the PWM range, all wheels are scaled down
  together, so the base keeps its direction and goes slower;
- the **reader** parses encoder frames (:class:`omnilab.robot.protocol.FrameParser`, which
  survives garbage and split reads) into wheel speeds, the body velocity (forward kinematics) and
  a dead-reckoned pose (the heading from an IMU when one is given), each with its time stamp.

Safety, in the order it is checked before every frame:

1. **e-stop** (:meth:`BaseDriver.estop`) latches: only stop frames (motors disabled, stop flags
   set) go out until :meth:`BaseDriver.reset`; a new command never clears it;
2. a **fault of the link** (port lost, controller silent for ``link_timeout``) sends stop
   frames (or nothing, when the port is gone) and shows in :attr:`BaseStatus.fault`;
3. the **host watchdog**: when no fresh command has come for ``command_timeout`` s (0.5 s), stop
   frames go out until a fresh command comes, so a stalled loop stops the base within
   ``command_timeout`` plus one send period; a command may also carry its own deadline
   (``valid_until``, on the driver's clock: the run loop's is its frame's capture time plus the
   largest age a frame may have), after which it is not fresh either, so a loop starved of CPU
   while the sender, at real-time priority, goes on cannot drive on a frame grown too old;
4. a command that is NaN, infinite or beyond ``max_speed`` / ``max_omega`` is never sent: it
   is recorded as a fault and the base is told to stop (the next valid command drives again).

Every way out sends stop frames before the port closes: :meth:`close`, the ``with`` block,
``atexit`` and the SIGINT and SIGTERM handlers the driver installs (when made in the main
thread; the previous handlers run after it, then SIGINT raises KeyboardInterrupt and SIGTERM
``SystemExit(143)``, so the program ends as a shell expects; a signal the process ignores, as a
background job ignores SIGINT, stays ignored). Nothing that happens in a thread is lost: an error
there becomes :attr:`BaseStatus.fault` with its message, which the run loop's sink reads.
The controller's own firmware watchdog (when it has one) is the last line: it stops the motors
when the PC goes quiet, even when the driver's process is killed.
"""

from __future__ import annotations

import atexit
import math
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import serial
from numpy.typing import NDArray

from omnilab.geometry import Pose2
from omnilab.params import Params, ParamsError, check_count, check_positive
from omnilab.planning.base import STOP, Command
from omnilab.robot.clock import Clock
from omnilab.robot.kinematics import OmniBase, body_to_wheels, fk_matrix
from omnilab.robot.protocol import (
    EncoderFrame,
    FrameFormat,
    drive_frame,
    encode_command,
    encoder_parser,
    stop_frame,
)


@dataclass(frozen=True)
class BaseParams(Params):
    """How the driver talks to the base, and what it may ask of it."""

    baudrate: int = 115200  # baud, 8N1
    send_rate: float = 50.0  # Hz, command frames per second
    command_timeout: float = 0.5  # s, host watchdog: no fresh command for this long -> stop frames
    link_timeout: float = 0.5  # s, no valid encoder frame for this long -> fault "controller silent"
    max_speed: float = 1.0  # m/s, largest |(vx, vy)| accepted; beyond it a command is a fault
    max_omega: float = 4.0  # rad/s, largest |omega| accepted
    pwm_per_rad_s: tuple[float, ...] = (19.68, 19.68, 19.68)  # PWM counts per rad/s of wheel speed, per channel (ASSUMPTION: fit on the robot: `omnilab base check`, notebook 08)
    pwm_offset: tuple[float, ...] = (20.0, 20.0, 20.0)  # PWM counts added to a non-zero command (motor dead band), per channel
    wheel_order: tuple[int, ...] = (0, 1, 2)  # kinematic wheel (index into OmniBase.wheel_angles) on each controller channel
    motor_sign: tuple[int, ...] = (1, 1, 1)  # +1/-1 per channel: does +PWM turn the wheel CCW about the centre?
    encoder_sign: tuple[int, ...] = (1, 1, 1)  # +1/-1 per channel: do CCW turns count up?
    encoder_order: tuple[int, ...] = (0, 1, 2)  # kinematic wheel each encoder channel measures (usually = wheel_order)
    encoder_period: float = 0.01  # s, the controller's encoder period (counts per frame / this = rate)
    stop_frames: int = 3  # stop frames sent when the driver closes
    max_encoder_gap: float = 0.1  # s, encoder frames lost in one gap beyond this -> fault "odometry gap" (shorter gaps are estimated and counted)
    follow_ratio: float = 0.3  # 1, a driven wheel whose measured rate (in the commanded direction) stays below this share of the commanded ...
    follow_time: float = 0.25  # s, ... for this long -> fault "wheel stuck" (a stuck wheel, an unplugged motor or encoder, a wrong sign)
    follow_min_speed: float = 1.0  # rad/s, commanded wheel rates below this are not checked
    follow_tau: float = 0.05  # s, time constant both rates are smoothed with (about the motors' lag)
    read_timeout: float = 0.02  # s, wall time one serial read waits
    realtime_priority: int = 10  # 1, SCHED_FIFO priority (1-99) the sender thread asks for (Linux); 0 = normal scheduling
    base: OmniBase = field(default_factory=OmniBase)  # wheels and drive train
    frame: FrameFormat = field(default_factory=FrameFormat)  # the wire format

    def __post_init__(self) -> None:
        check_count("baudrate", self.baudrate, 1)
        for name in ("send_rate", "command_timeout", "link_timeout", "max_speed", "max_omega",
                     "encoder_period", "read_timeout"):
            check_positive(name, getattr(self, name))
        check_count("stop_frames", self.stop_frames, 1)
        check_count("realtime_priority", self.realtime_priority, 0)
        if self.realtime_priority > 99:
            raise ParamsError(f"realtime_priority must lie in 0 (normal scheduling) to 99, got {self.realtime_priority}")
        for name in ("max_encoder_gap", "follow_time", "follow_min_speed", "follow_tau"):
            check_positive(name, getattr(self, name))
        if not (math.isfinite(self.follow_ratio) and 0 <= self.follow_ratio < 1):
            raise ParamsError(f"follow_ratio must lie in [0, 1), got {self.follow_ratio}")
        n = self.base.n_wheels
        if self.frame.n_wheels != n:
            raise ParamsError(f"frame format has {self.frame.n_wheels} wheel channels, the base {n} wheels")
        for name in ("pwm_per_rad_s", "pwm_offset", "wheel_order", "motor_sign", "encoder_sign", "encoder_order"):
            value = tuple(getattr(self, name))
            object.__setattr__(self, name, value)
            if len(value) != n:
                raise ParamsError(f"{name} needs one value per wheel ({n}), got {value}")
        for i, (s, o) in enumerate(zip(self.pwm_per_rad_s, self.pwm_offset)):
            check_positive(f"pwm_per_rad_s[{i}]", s)
            if not (math.isfinite(o) and 0 <= o < self.frame.command_limit):
                raise ParamsError(f"pwm_offset[{i}] must lie in [0, {self.frame.command_limit}), got {o}")
        for name in ("wheel_order", "encoder_order"):
            if sorted(getattr(self, name)) != list(range(n)):
                raise ParamsError(f"{name} must be a permutation of 0..{n - 1}, got {getattr(self, name)}")
        for name in ("motor_sign", "encoder_sign"):
            if any(s not in (1, -1) for s in getattr(self, name)):
                raise ParamsError(f"{name} must hold +1 or -1 per channel, got {getattr(self, name)}")

    @property
    def send_period(self) -> float:
        """s between command frames."""
        return 1.0 / self.send_rate


# --- the pure conversions (the driver's threads call these) -------------------------------------
def wheel_speeds_to_pwm(params: BaseParams, w: NDArray[np.float64]) -> tuple[tuple[int, ...], float]:
    """Kinematic wheel speeds (W,) rad/s -> PWM counts per controller channel, and the factor
    (<= 1) by which all wheels were slowed so that none exceeds the PWM range."""
    w = np.asarray(w, dtype=float)
    order = list(params.wheel_order)
    wc = w[order]  # per channel
    scale = np.asarray(params.pwm_per_rad_s)
    offset = np.asarray(params.pwm_offset)
    w_max = (params.frame.command_limit - offset) / scale
    mag = np.abs(wc)
    factor = float(min(1.0, np.min(np.where(mag > 0, w_max / np.maximum(mag, 1e-300), np.inf))))
    wc = wc * factor
    pwm = np.where(np.abs(wc) > 1e-9, np.sign(wc) * (offset + np.abs(wc) * scale), 0.0) * np.asarray(params.motor_sign)
    lim = params.frame.command_limit
    return tuple(int(p) for p in np.clip(np.rint(pwm), -lim, lim)), factor


def counts_to_wheel_speeds(params: BaseParams, counts: Sequence[int]) -> NDArray[np.float64]:
    """Encoder counts of one period per channel -> kinematic wheel speeds (W,) rad/s."""
    c = np.asarray(counts, dtype=float) * np.asarray(params.encoder_sign)
    w = np.zeros(params.base.n_wheels)
    w[list(params.encoder_order)] = c * (2 * math.pi) / (params.base.counts_per_wheel_rev * params.encoder_period)
    return w


def check_command(params: BaseParams, command: Command | Sequence[float]) -> tuple[Command | None, str]:
    """(the command, "") when it may be sent, else (None, why not): NaN, inf, beyond the limits."""
    if isinstance(command, Command):
        vx, vy, om = command.vx, command.vy, command.omega
    else:
        try:
            vx, vy, om = (float(x) for x in command)
        except (TypeError, ValueError):
            return None, f"not three numbers (vx, vy, omega): {command!r}"
    if not all(math.isfinite(x) for x in (vx, vy, om)):
        return None, f"not finite: vx={vx}, vy={vy}, omega={om}"
    if math.hypot(vx, vy) > params.max_speed * (1 + 1e-9):
        return None, f"speed {math.hypot(vx, vy):.3f} m/s beyond max_speed {params.max_speed} m/s"
    if abs(om) > params.max_omega * (1 + 1e-9):
        return None, f"omega {om:.3f} rad/s beyond max_omega {params.max_omega} rad/s"
    return (command if isinstance(command, Command) else Command(vx, vy, om)), ""


@dataclass(frozen=True, slots=True)
class Fault:
    """Something that went wrong, with the driver's clock time."""

    time: float  # s, driver clock
    kind: str  # "command" | "estop" | "silent" | "lost" | "thread" | "stuck" | "gap"
    message: str


# Fault.kind -> the kind of stop a run reports (omnilab.pipeline.PipelineResult.stop)
_STOP_KINDS = (("command", "limit"), ("estop", "e-stop"), ("silent", "controller silent"), ("lost", "port lost"),
               ("thread", "driver failed"), ("stuck", "wheel stuck"), ("gap", "odometry gap"))


def fault_kind(faults: Sequence[Fault], message: str | None = None) -> str:
    """The stop kind ("e-stop", "controller silent", "port lost", "limit", "wheel stuck",
    "odometry gap", "driver failed") of the fault with ``message`` (default: the newest fault)."""
    match = [f for f in faults if message is None or f.message == message]
    if not match:
        return "e-stop" if message and message.startswith("e-stop") else "base fault"
    return dict(_STOP_KINDS).get(match[-1].kind, match[-1].kind)


@dataclass(frozen=True, eq=False)
class BaseStatus:
    """A snapshot of the driver, safe to read from any thread."""

    time: float  # s, driver clock
    link: str  # "ok" | "waiting" (no encoder frame yet) | "silent" | "lost" | "fault" (a thread failed) | "closed"
    estop: bool  # latched e-stop
    watchdog: bool  # the host watchdog is holding the base (no fresh command)
    fault: str | None  # the fault that stops the base right now, with its message (None = none)
    faults: tuple[Fault, ...]  # every fault so far (the newest 100)
    command: Command  # the command being sent (after the checks)
    pwm: tuple[int, ...]  # PWM counts of the last frame sent
    driving: bool  # the last frame sent drove the motors (not a stop frame)
    frames_sent: int
    frames_received: int
    bad_crc: int  # candidate encoder frames with a wrong CRC
    dropped_bytes: int  # received bytes that were not part of an encoder frame
    wheel_speeds: NDArray[np.float64]  # (W,) rad/s from the last encoder frame
    velocity: NDArray[np.float64]  # (3,) (vx, vy, omega) robot frame, forward kinematics
    pose: Pose2  # dead-reckoned pose since the start (or the last reset_odometry)
    encoder_time: float  # s, driver clock when the last encoder frame arrived (nan: none yet)
    imu_yaw: float | None  # rad, last IMU yaw (None without an IMU)
    encoder_totals: tuple[int, ...]  # cumulative counts per channel (as received)
    encoder_gaps: int = 0  # gaps in the encoder frames found (frames lost on the link)
    encoder_estimated: int = 0  # encoder frames lost in them, whose counts the odometry estimated

    @property
    def ok(self) -> bool:
        """May the base drive (no e-stop, no active fault)?"""
        return not self.estop and self.fault is None

    def line(self) -> str:
        """The one-line status for a notebook or a terminal."""
        v = self.velocity
        flag = "E-STOP" if self.estop else ("WATCHDOG" if self.watchdog else ("DRIVE" if self.driving else "idle"))
        parts = [f"link {self.link}", flag, f"sent {self.frames_sent}", f"enc {self.frames_received}",
                 f"v ({v[0]:+.2f}, {v[1]:+.2f}) m/s {v[2]:+.2f} rad/s",
                 f"crc errors {self.bad_crc}", f"faults {len(self.faults)}"]
        if self.encoder_gaps:
            parts.append(f"odometry gaps {self.encoder_gaps} ({self.encoder_estimated} frames estimated)")
        if self.fault:
            parts.append(f"FAULT: {self.fault}")
        return " | ".join(parts)


class BaseError(RuntimeError):
    """The port could not be opened, or a call was made on a closed driver."""


class BaseDriver:
    """The serial driver of the omni base (see the module docstring).

    ``port`` is a pyserial URL; ``imu`` an optional callable returning the yaw in rad (used for
    the odometry's heading); ``clock`` the time line (wall time by default; a sped-up
    :class:`~omnilab.robot.clock.Clock` for closed-loop tests); ``dry_run`` computes and reports
    every command but only ever sends stop frames. ``handle_signals`` installs the SIGINT and
    SIGTERM handlers (only possible from the main thread; skipped elsewhere).
    """

    def __init__(self, port: str, params: BaseParams = BaseParams(),  # noqa: B008 (frozen)
                 imu: Callable[[], float] | None = None, clock: Clock | None = None,
                 dry_run: bool = False, handle_signals: bool = True, open_now: bool = True) -> None:
        self.port_url = port
        self.params = params
        self.imu = imu
        self.clock = clock or Clock()
        self.dry_run = dry_run
        self._handle_signals = handle_signals
        self._lock = threading.RLock()
        self._write_lock = threading.RLock()  # re-entrant: a signal handler may close() mid-write
        self._stop = threading.Event()
        self._fk = fk_matrix(params.base)
        self._fmt = params.frame
        self._stop_bytes = encode_command(self._fmt, stop_frame(self._fmt))
        self._parser = encoder_parser(self._fmt)
        n = params.base.n_wheels
        # state (under self._lock)
        self._command = STOP
        self._direct: tuple[str, NDArray[np.float64]] | None = None  # ("wheels", rad/s) | ("pwm", counts)
        self._command_time = -math.inf
        self._valid_until = math.inf  # s, driver clock: the command's own deadline (see command())
        self._estop = False
        self._faults: deque[Fault] = deque(maxlen=100)
        self._link_fault: str | None = None
        self._link = "closed"
        self._pwm: tuple[int, ...] = (0,) * n
        self._driving = False
        self._watchdog = True
        self._sent = 0
        self._wheels = np.zeros(n)
        self._velocity = np.zeros(3)
        self._pose = (0.0, 0.0, 0.0)
        self._enc_time = math.nan
        self._imu_yaw: float | None = None
        self._totals = [0] * n
        self._opened_at = math.nan
        # odometry across lost encoder frames (see _on_frames)
        self._enc_anchor: float | None = None  # driver clock time of encoder frame 0 had it come without delay
        self._enc_index = 0  # encoder frames so far, received and estimated
        self._lateness: deque[float] = deque(maxlen=10)  # periods late, of the newest frame of each read
        self._recent: deque[tuple[int, ...]] = deque(maxlen=10)  # counts of the newest frames (kinematic order)
        self._gaps = 0
        self._estimated = 0
        # the wheels following their commands (see _follow)
        self._wheel_cmd = np.zeros(n)  # rad/s per kinematic wheel of the last body-velocity drive frame
        self._wheel_cmd_time = -math.inf  # driver clock time that frame was made
        self._cmd_f = np.zeros(n)  # both smoothed over follow_tau
        self._meas_f = np.zeros(n)
        self._unfollowed = np.zeros(n)  # s each wheel has not followed
        self._wheel_fault: str | None = None  # latched "wheel stuck" / "odometry gap" fault
        self.send_times: deque[float] = deque(maxlen=100_000)  # time.monotonic() s of each frame sent
        self.cpu_time = {"sender": 0.0, "reader": 0.0}  # s of CPU each thread used
        self.scheduling = ""  # how the sender thread is scheduled, once it runs (see _realtime)
        self._ser: serial.SerialBase | None = None
        self._threads: list[threading.Thread] = []
        self._closed = False
        self._prev_handlers: dict[int, object] = {}
        self.signalled: int | None = None  # the SIGINT / SIGTERM that closed the driver, if one did
        # True: after the stop frames the signal raises (KeyboardInterrupt, SystemExit(143)); False: it
        # only closes the driver and sets ``signalled`` (a run loop that ends itself: no exception
        # lands inside a compiled kernel or a half-done tick)
        self.raise_on_signal = True
        if open_now:
            self.open()

    # --- life cycle ----------------------------------------------------------------------------
    def open(self) -> BaseDriver:
        if self._ser is not None:
            return self
        try:
            self._ser = serial.serial_for_url(self.port_url, baudrate=self.params.baudrate, bytesize=8,
                                              parity="N", stopbits=1, timeout=self.params.read_timeout,
                                              write_timeout=0.5)
        except (serial.SerialException, OSError, ValueError) as exc:
            hint = ""
            if "ermission" in str(exc):
                hint = " (add yourself to the 'dialout' group: sudo usermod -aG dialout $USER, then log in again)"
            raise BaseError(f"cannot open the base's port {self.port_url!r}: {exc}{hint}") from None
        with self._lock:
            self._link = "waiting"
            self._opened_at = self.clock.now()
        self._closed = False
        atexit.register(self.close)
        if self._handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                if signal.getsignal(sig) != signal.SIG_IGN:  # ignored (a background job's SIGINT): left so
                    self._prev_handlers[sig] = signal.signal(sig, self._on_signal)
        self._threads = [threading.Thread(target=self._guard(self._send_loop, "sender"), name="omnilab-base-sender", daemon=True),
                         threading.Thread(target=self._guard(self._read_loop, "reader"), name="omnilab-base-reader", daemon=True)]
        for t in self._threads:
            t.start()
        return self

    def __enter__(self) -> BaseDriver:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the threads, send stop frames, close the port. Safe to call more than once and
        from a signal handler."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=1.0)
        ser = self._ser
        if ser is not None:
            try:
                with self._write_lock:
                    for _ in range(self.params.stop_frames):
                        ser.write(self._stop_bytes)
                    ser.flush()
                    self._sent += self.params.stop_frames
            except (serial.SerialException, OSError, ValueError):
                pass  # the port is gone: nothing can be sent (the firmware watchdog must stop it)
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass
        with self._lock:
            self._link = "closed" if self._link != "lost" else "lost"
            self._driving = False
        atexit.unregister(self.close)
        for sig, prev in self._prev_handlers.items():
            try:
                if signal.getsignal(sig) == self._on_signal:
                    signal.signal(sig, prev)  # type: ignore[arg-type]
            except (ValueError, TypeError):
                pass
        self._prev_handlers = {}

    def _on_signal(self, signum: int, frame: object) -> None:
        prev = self._prev_handlers.get(signum)
        self.signalled = signum
        self.close()
        if not self.raise_on_signal:
            return  # the caller's loop reads ``signalled`` and ends (nothing raised mid-computation)
        if callable(prev):  # Python's own SIGINT handler raises KeyboardInterrupt
            prev(signum, frame)
            return
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise SystemExit(128 + signum)  # the status a shell expects of a process ended by the signal

    @property
    def closed(self) -> bool:
        return self._closed

    # --- commands ------------------------------------------------------------------------------
    def command(self, vx: float | Command = 0.0, vy: float = 0.0, omega: float = 0.0,
                valid_until: float = math.inf) -> bool:
        """Ask for a body velocity (robot frame, m/s, m/s, rad/s) or a :class:`Command`, to be
        sent until the host watchdog's ``command_timeout`` or ``valid_until`` (s, on
        :attr:`clock`), whichever comes first; then stop frames.

        Returns True when accepted. NaN, inf or a command beyond the limits is refused: a fault
        is recorded and the base is told to stop. A command renews the host watchdog either way;
        it never clears an e-stop."""
        cmd_in = vx if isinstance(vx, Command) else (vx, vy, omega)
        cmd, why = check_command(self.params, cmd_in)
        now = self.clock.now()
        with self._lock:
            if self._closed:
                raise BaseError("the base driver is closed")
            self._direct = None
            if cmd is None:
                self._fault("command", f"refused command ({why}): the base is told to stop", now)
                self._command = STOP
            else:
                self._command = cmd
            self._command_time = now
            self._valid_until = float(valid_until)
        return cmd is not None

    def command_wheels(self, w: Sequence[float]) -> bool:
        """Ask for wheel speeds (W,) rad/s directly (the wiring check), under the same watchdog,
        e-stop and limits: a wheel speed the PWM range cannot give, or NaN, is a fault and a stop."""
        p = self.params
        a = np.asarray(w, dtype=float).reshape(-1)
        w_max = (p.frame.command_limit - np.asarray(p.pwm_offset)) / np.asarray(p.pwm_per_rad_s)
        w_max_wheel = np.empty_like(w_max)
        w_max_wheel[list(p.wheel_order)] = w_max
        why = ""
        if a.shape != (p.base.n_wheels,):
            why = f"needs {p.base.n_wheels} wheel speeds, got shape {a.shape}"
        elif not np.all(np.isfinite(a)):
            why = f"not finite: {a}"
        elif np.any(np.abs(a) > w_max_wheel):
            why = f"wheel speeds {np.round(a, 3)} rad/s beyond the PWM range ({np.round(w_max_wheel, 2)})"
        return self._set_direct("wheels", a, why)

    def command_pwm(self, pwm: Sequence[int]) -> bool:
        """Send these PWM counts per controller channel (the PWM fit), under the same watchdog and
        e-stop; beyond the command range (or not whole numbers) is a fault and a stop."""
        lim = self.params.frame.command_limit
        a = np.asarray(pwm, dtype=float).reshape(-1)
        why = ""
        if a.shape != (self.params.frame.n_wheels,):
            why = f"needs {self.params.frame.n_wheels} PWM values, got shape {a.shape}"
        elif not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
            why = f"PWM must be whole numbers, got {a}"
        elif np.any(np.abs(a) > lim):
            why = f"PWM {a.astype(int)} beyond -{lim}..{lim}"
        return self._set_direct("pwm", a, why)

    def _set_direct(self, kind: str, value: NDArray[np.float64], why: str) -> bool:
        now = self.clock.now()
        with self._lock:
            if self._closed:
                raise BaseError("the base driver is closed")
            if why:
                self._fault("command", f"refused {kind} command ({why}): the base is told to stop", now)
                self._direct, self._command = None, STOP
            else:
                self._direct = (kind, value.copy())
                self._command = STOP
            self._command_time = now
            self._valid_until = math.inf
        return not why

    def stop(self) -> None:
        """A fresh stop command (not an e-stop: the next command drives again)."""
        self.command(STOP)

    def estop(self, reason: str = "e-stop pressed") -> None:
        """Latch the e-stop: stop frames with the motors disabled until :meth:`reset`."""
        with self._lock:
            if not self._estop:
                self._fault("estop", reason, self.clock.now())
            self._estop = True
            self._command, self._direct = STOP, None
        self._send_now()

    def reset(self) -> None:
        """Clear the e-stop and a latched "wheel stuck" or "odometry gap" fault (a controller-silent
        fault clears by itself when frames come again). The command is a stop: driving needs a
        fresh command after a reset."""
        with self._lock:
            self._estop = False
            self._command, self._direct = STOP, None
            self._command_time = -math.inf
            if self._link == "silent":
                self._link_fault = None
            self._wheel_fault = None
            self._unfollowed[:] = 0.0

    def reset_odometry(self, pose: Pose2 | None = None) -> None:
        with self._lock:
            p = pose or Pose2(0.0, 0.0, 0.0)
            self._pose = (p.x, p.y, p.theta)

    def _fault(self, kind: str, message: str, now: float) -> None:
        self._faults.append(Fault(now, kind, message))

    # --- what the loop reads -------------------------------------------------------------------
    def status(self) -> BaseStatus:
        now = self.clock.now()
        with self._lock:
            # closed from the moment close() begins (its threads and stop frames take a while):
            # a reader that sees ``closed`` never reads a link that is still "ok"
            link = "closed" if self._closed and self._link != "lost" else self._link
            return BaseStatus(
                time=now, link=link, estop=self._estop, watchdog=self._watchdog,
                fault=self._active_fault(), faults=tuple(self._faults), command=self._command,
                pwm=self._pwm, driving=self._driving and not self._closed, frames_sent=self._sent,
                frames_received=self._parser.frames, bad_crc=self._parser.bad_crc,
                dropped_bytes=self._parser.dropped_bytes, wheel_speeds=self._wheels.copy(),
                velocity=self._velocity.copy(), pose=Pose2(*self._pose), encoder_time=self._enc_time,
                imu_yaw=self._imu_yaw, encoder_totals=tuple(self._totals), encoder_gaps=self._gaps,
                encoder_estimated=self._estimated)

    def _active_fault(self) -> str | None:
        if self._estop:
            return "e-stop latched: call reset() to drive again"
        return self._link_fault or self._wheel_fault

    # --- the sender ----------------------------------------------------------------------------
    def _guard(self, fn: Callable[[], None], name: str) -> Callable[[], None]:
        def run() -> None:
            try:
                fn()
            except (serial.SerialException, OSError) as exc:
                self._lose(f"port {self.port_url} lost ({name}): {exc}")
            except Exception as exc:  # never lost in a thread: it becomes the driver's fault
                self._lose(f"{name} thread failed: {type(exc).__name__}: {exc}", kind="thread")
            finally:
                self.cpu_time[name] += time.thread_time()
        return run

    def _lose(self, message: str, kind: str = "lost") -> None:
        with self._lock:
            self._link = "lost" if kind == "lost" else "fault"
            self._link_fault = message
            self._driving = False
            self._fault(kind, message, self.clock.now())
        if kind == "lost":
            self._stop.set()  # the port is gone; after a failure in the code, the other thread
            # (still running) keeps sending stop frames

    def _next_frame(self, now: float) -> tuple[bytes, tuple[int, ...], bool]:
        """The frame to send now, by the safety order of the module docstring."""
        p = self.params
        with self._lock:
            # the link: a controller that stays silent is a fault (and clears when it talks again)
            last = self._enc_time if not math.isnan(self._enc_time) else self._opened_at
            if self._link in ("ok", "waiting") and now - last > p.link_timeout:
                msg = (f"controller silent: no valid encoder frame for {now - last:.2f} s "
                       f"(link_timeout {p.link_timeout} s) on {self.port_url}")
                self._link, self._link_fault = "silent", msg
                self._fault("silent", msg, now)
            self._watchdog = now - self._command_time > p.command_timeout or now > self._valid_until
            cmd, direct = self._command, self._direct
            self._wheel_cmd[:] = 0.0
            if (self._estop or self._link_fault is not None or self._wheel_fault is not None or self._watchdog
                    or (cmd == STOP and direct is None)):
                return self._stop_bytes, (0,) * self._fmt.n_wheels, False
        factor = 1.0
        if direct is not None and direct[0] == "pwm":
            pwm = tuple(int(x) for x in direct[1])
        else:
            w = direct[1] if direct is not None else body_to_wheels(p.base, cmd.as_array())
            pwm, factor = wheel_speeds_to_pwm(p, w)
        if self.dry_run or not any(pwm):
            return self._stop_bytes, pwm if self.dry_run else (0,) * len(pwm), False
        if direct is None:  # a body velocity: the wheels must follow it (the bench checks' own commands are not watched)
            with self._lock:
                self._wheel_cmd[:] = w * factor
                self._wheel_cmd_time = now
        return encode_command(self._fmt, drive_frame(self._fmt, pwm)), pwm, True

    def _send_now(self) -> None:
        """Send a frame at once (an e-stop does not wait for the next period)."""
        ser = self._ser
        if ser is None or self._closed:
            return
        try:
            with self._write_lock:
                data, pwm, driving = self._next_frame(self.clock.now())
                ser.write(data)
        except (serial.SerialException, OSError) as exc:
            self._lose(f"port {self.port_url} lost: {exc}")

    def _realtime(self) -> None:
        """Ask for real-time scheduling (SCHED_FIFO at ``realtime_priority``) for the calling thread,
        the sender: it then runs as soon as its period comes, whatever else the computer does (it
        still needs the interpreter lock). Without the right (no CAP_SYS_NICE, an rtprio limit of 0,
        not Linux) it keeps normal scheduling; :attr:`scheduling` says which, and why."""
        prio = self.params.realtime_priority
        if not prio:
            self.scheduling = "normal (realtime_priority 0)"
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))  # 0: this thread (Linux)
        except (AttributeError, OSError) as exc:
            why = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
            self.scheduling = (f"normal (SCHED_FIFO priority {prio} refused: {why}; allow it with an rtprio limit "
                               "in /etc/security/limits.conf or CAP_SYS_NICE)")
            return
        self.scheduling = f"SCHED_FIFO priority {prio}"

    def _send_loop(self) -> None:
        ser = self._ser
        assert ser is not None
        self._realtime()
        period = self.params.send_period
        t_next = self.clock.now()
        while not self._stop.is_set():
            now = self.clock.now()
            # decided and written under one lock: an e-stop between the two cannot be overtaken
            with self._write_lock:
                if self._stop.is_set():
                    break
                data, pwm, driving = self._next_frame(now)
                t_write = time.monotonic()
                ser.write(data)
            self.send_times.append(t_write)
            with self._lock:
                self._sent += 1
                self._pwm, self._driving = pwm, driving
            t_next += period
            if t_next < now - period:  # fell far behind (a suspended process): do not burst
                t_next = now
            wait = self.clock.to_wall(t_next - self.clock.now())
            if wait > 0:
                self._stop.wait(wait)

    # --- the reader ----------------------------------------------------------------------------
    def _read_loop(self) -> None:
        ser = self._ser
        assert ser is not None
        while not self._stop.is_set():
            data = ser.read(max(1, min(ser.in_waiting, 4096)))
            if not data:
                continue
            now = self.clock.now()
            frames = self._parser.feed(data)
            if frames:
                self._on_frames(frames, now)

    def _on_frames(self, frames: list[EncoderFrame], now: float) -> None:
        """Integrate the encoder frames of one read (all arrived at ``now``).

        The controller sends one frame per ``encoder_period`` with the counts of that period, so a
        frame lost on the link loses its counts. Lost frames are found by time: frame k should
        arrive at ``anchor + k * period`` (the anchor such that no frame came early); when even
        the least late of the last ten reads is late by a period or more, that many frames were
        lost. Their counts are estimated as the mean of the ten newest frames (the wheels'
        recent rate) and integrated, and the gap counted (:attr:`BaseStatus.encoder_gaps`,
        ``encoder_estimated``); a gap longer than ``max_encoder_gap`` is the fault "odometry gap"."""
        p = self.params
        period = p.encoder_period
        yaw = None
        if self.imu is not None:
            yaw = float(self.imu())
        with self._lock:
            for f in frames:
                self._integrate(f.counts, yaw)
            self._enc_index += len(frames)
            k_last = self._enc_index - 1
            if self._enc_anchor is None or now - self._enc_anchor < k_last * period:
                shift = 0.0 if self._enc_anchor is None else (k_last * period - (now - self._enc_anchor)) / period
                self._enc_anchor = now - k_last * period  # this frame came earliest: the new zero of lateness
                self._lateness = deque((x + shift for x in self._lateness), maxlen=self._lateness.maxlen)
            self._lateness.append((now - self._enc_anchor) / period - k_last)
            if len(self._lateness) == self._lateness.maxlen and min(self._lateness) >= 0.75:
                lost = int(round(min(self._lateness)))
                self._gaps += 1
                self._estimated += lost
                self._enc_index += lost
                self._lateness = deque((x - lost for x in self._lateness), maxlen=self._lateness.maxlen)
                mean = np.mean(np.asarray(self._recent, dtype=float), axis=0) if self._recent else 0.0
                for _ in range(lost):
                    self._integrate(tuple(np.rint(np.broadcast_to(mean, (p.base.n_wheels,))).astype(int)), yaw,
                                    record=False)
                if lost * period > p.max_encoder_gap and self._wheel_fault is None:
                    msg = (f"odometry gap: {lost} encoder frames ({lost * period:.2f} s) lost on the link "
                           f"(> max_encoder_gap {p.max_encoder_gap} s); the pose is no longer known")
                    self._wheel_fault = msg
                    self._fault("gap", msg, now)
            self._follow(len(frames))
            self._imu_yaw = yaw
            self._enc_time = now
            if self._link in ("waiting", "silent"):
                if self._link == "silent":
                    self._fault("silent", "controller talks again: link restored", now)
                self._link, self._link_fault = "ok", None

    def _integrate(self, counts: Sequence[int], yaw: float | None, record: bool = True) -> None:
        """One encoder period of ``counts`` (channel order) into wheel speeds, velocity and pose."""
        p = self.params
        w = counts_to_wheel_speeds(p, counts)
        v = self._fk @ w
        dt = p.encoder_period
        x, y, th = self._pose
        th_new = yaw if yaw is not None and math.isfinite(yaw) else th + v[2] * dt
        th_mid = 0.5 * (th + th_new)
        c, s = math.cos(th_mid), math.sin(th_mid)
        self._pose = (x + (c * v[0] - s * v[1]) * dt, y + (s * v[0] + c * v[1]) * dt, th_new)
        if record:
            self._totals = [a + b for a, b in zip(self._totals, counts)]
            self._recent.append(tuple(int(c) for c in counts))
            self._wheels, self._velocity = w, v

    def _follow(self, n_frames: int) -> None:
        """Do the driven wheels follow their commands? Both rates smoothed over ``follow_tau``; a
        wheel commanded above ``follow_min_speed`` whose measured rate in the commanded direction
        stays below ``follow_ratio`` of it for ``follow_time`` is the fault "wheel stuck"."""
        p = self.params
        dt = n_frames * p.encoder_period
        if dt > 0.5 * p.follow_time or self.clock.now() - self._wheel_cmd_time > 3 * p.send_period:
            # a backlog read at once (the process stood still) or no drive frame of late: these counts
            # do not answer the command being sent now; start over
            self._cmd_f[:] = self._meas_f[:] = self._unfollowed[:] = 0.0
            return
        a = -math.expm1(-dt / p.follow_tau)
        self._cmd_f += a * (self._wheel_cmd - self._cmd_f)
        self._meas_f += a * (self._wheels - self._meas_f)
        mag = np.abs(self._cmd_f)
        along = self._meas_f * np.sign(self._cmd_f)
        bad = (mag > p.follow_min_speed) & (along < p.follow_ratio * mag)
        self._unfollowed = np.where(bad, self._unfollowed + dt, 0.0)
        if self._wheel_fault is None and np.any(self._unfollowed >= p.follow_time):
            k = int(np.argmax(self._unfollowed))
            why = "turns the wrong way" if along[k] < -p.follow_ratio * mag[k] else "does not turn"
            msg = (f"wheel stuck: wheel {k} {why}: commanded {self._cmd_f[k]:+.2f} rad/s, measured "
                   f"{self._meas_f[k]:+.2f} rad/s for {self._unfollowed[k]:.2f} s (a stuck wheel, an unplugged "
                   f"motor or encoder, or a wrong motor_sign / encoder_sign: run `omnilab base check`)")
            self._wheel_fault = msg
            self._fault("stuck", msg, self.clock.now())
