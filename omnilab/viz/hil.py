"""Hardware in the loop in a notebook: the base's status line, jog sliders, the e-stop button,
and the Rerun logger of a run on the robot (notebook 08).

The widgets are thin: every action is a call on the :class:`~omnilab.robot.base.BaseDriver`
(:meth:`estop`, :meth:`reset`) or on a :class:`~omnilab.robot.jog.DeadMan` (the jog sliders);
under test (``OMNILAB_TESTING=1``) they are built but nothing waits for a click. Once the driver
is closed (the notebook's last cell closes it) every widget says so, and which cell reopens it,
instead of doing nothing. The status line's colour means one thing each: green driving, grey idle
(or closed), orange a warning, red a fault or the e-stop (:func:`base_state`).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import rerun as rr

from omnilab import viz
from omnilab.geometry import Pose2
from omnilab.loop import Hook, RunSummary, Step
from omnilab.robot.base import BaseDriver
from omnilab.robot.jog import DeadMan
from omnilab.testing import is_headless

REOPEN = "run the cells from <i>Connect</i> on again to reopen it"  # where notebook 08 opens the base

COLOURS = (("driving", "#080"), ("idle", "#666"), ("closed", "#666"), ("warning", "#c60"), ("fault", "#c00"))


def base_state(status: Any, previous: Any = None) -> tuple[str, str]:
    """(state, why) of a :class:`~omnilab.robot.base.BaseStatus`: "fault" (the e-stop, a lost or
    silent link, an active fault), "warning" (no encoder frame yet, odometry gaps estimated since
    the ``previous`` status), "driving" (the last frame drove the motors), "idle" (stop frames:
    nothing asked, or the host watchdog holds the base) or "closed"."""
    s = status
    gaps = s.encoder_gaps - (previous.encoder_gaps if previous is not None else 0)
    if s.link == "closed":
        return "closed", "the base is closed"
    if s.estop:
        return "fault", "E-STOP latched"
    if s.fault or s.link in ("lost", "silent", "fault"):
        return "fault", s.fault or f"link {s.link}"
    if s.link == "waiting":
        return "warning", "no encoder frame yet"
    if gaps > 0:
        return "warning", f"{gaps} new odometry gaps estimated (frames lost on the link)"
    if s.driving:
        return "driving", "driving"
    return "idle", "idle (host watchdog: no fresh command)" if s.watchdog else "idle"


def colour(state: str) -> str:
    return dict(COLOURS)[state]


def _closed_note(driver: BaseDriver, note: Any, reopen: str) -> bool:
    """True (and says so in ``note``) when ``driver`` is closed."""
    if driver.closed:
        note.value = f"<b style='color:{colour('closed')}'>the base is closed: {reopen}</b>"
        return True
    return False

class StatusLine(Hook):
    """A live one-line status of the base (link, frames per second, watchdog, e-stop, faults),
    refreshed every ``every`` s by a thread while shown; :meth:`text` gives it once. Given to a
    run as a hook, it adds why the run's ticks stopped (counts by kind, and the newest reason)."""

    def __init__(self, driver: BaseDriver, every: float = 0.25) -> None:
        import ipywidgets as w

        from omnilab.robot.run import StopLog

        self.driver, self.every = driver, every
        self.stops = StopLog()
        self.last_stop = ""
        self._last = (time.monotonic(), driver.status().frames_received)
        self._previous = driver.status()  # the status of the last refresh (new odometry gaps: a warning)
        self.widget = w.HTML(value=self._html())
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.followers: list[Any] = []  # callables refreshed with the line (the e-stop's state)

    def text(self) -> str:
        s = self.driver.status()
        now, n = time.monotonic(), s.frames_received
        t0, n0 = self._last
        fps = (n - n0) / (now - t0) if now > t0 else 0.0
        self._last = (now, n)
        state, why = base_state(s, self._previous)
        self._previous = s
        line = s.line().replace(" | WATCHDOG | ", " | idle | ")  # the watchdog holding a base at rest is no fault
        if state == "closed":
            return f"closed: the base is closed ({REOPEN.replace('<i>', '').replace('</i>', '')}) | {line}"
        text = f"{why} | {line} | encoder {fps:.0f} frames/s"
        if self.stops.counts:
            text += f" | {self.stops.line()} | last stop: {self.last_stop}"
        return text

    def step(self, step: Step) -> None:
        self.stops.step(step)
        r = step.result
        kind = "no frame yet" if r is None else r.stop
        if kind:
            self.last_stop = f"{kind} at tick {step.tick.index}"

    def _html(self) -> str:
        previous, s = self._previous, self.driver.status()
        text = self.text()
        return f"<pre style='color:{colour(base_state(s, previous)[0])};margin:0'>{text}</pre>"

    def refresh(self) -> None:
        """Redraw the line (and its followers) now."""
        self.widget.value = self._html()
        for f in self.followers:
            f()

    def start(self, info: Any = None) -> Any:
        """Start refreshing; returns the widget to display. (As a run's hook, the run's start
        ``info`` changes nothing: the line refreshes already.)"""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="omnilab-status", daemon=True)
            self._thread.start()
        return self.widget

    def _run(self) -> None:
        while not self._stop.wait(self.every) and not self.driver.closed:
            self.refresh()
        self.refresh()  # the last word: closed (grey), not the last state it drew

    def stop(self) -> None:
        self._stop.set()
        if self._thread is None:
            self.refresh()


class NotConfirmed(RuntimeError):
    """A :class:`Confirmation` was not given: the cell stops before the base moves."""


class Confirmation:
    """A safety question on the real robot ("the robot is lifted, its wheels free"), answered by
    ticking a box. :meth:`require` in the cell that moves the base raises :class:`NotConfirmed`
    while the box is unticked, so a Run All stops there, before a wheel turns; tick it and run
    that cell again. (A widget's click cannot arrive while a cell runs, so the cell cannot wait
    for it in a loop.) Headless (:func:`omnilab.testing.is_headless`: no browser, nobody to ask)
    it counts as given and says so: a headless run never blocks. ``ask=False`` (the emulated
    robot, which the notebook lifts and places itself) asks nothing."""

    def __init__(self, question: str, ask: bool = True) -> None:
        import ipywidgets as w

        self.question, self.ask = question, ask
        self.box = w.Checkbox(value=False, description=question, indent=False,
                              layout=w.Layout(width="auto"), style={"description_width": "initial"})
        self.widget = w.VBox([w.HTML(f"<b style='color:{colour('warning')}'>Before the next cell:</b>"), self.box])

    @property
    def given(self) -> bool:
        return not self.ask or bool(self.box.value) or is_headless()

    def require(self) -> str:
        """'' when given; raises :class:`NotConfirmed` when not."""
        if not self.ask or self.box.value:
            return ""
        if is_headless():
            return f"(headless: nobody to ask, taken as confirmed: {self.question})"
        raise NotConfirmed(f"not confirmed: {self.question}. Tick the box above, then run this cell again.")


def estop_panel(driver: BaseDriver, status: StatusLine | None = None, reopen: str = REOPEN) -> Any:
    """A large red E-STOP button (latches), a RESET button and the e-stop's state beside them
    (refreshed on every click, and with ``status``'s line when given). On a closed driver the
    buttons say that the base is closed and ``reopen`` (which cell opens it again)."""
    import ipywidgets as w

    stop = w.Button(description="E-STOP", button_style="danger",
                    layout=w.Layout(width="240px", height="80px"),
                    style={"font_size": "28px", "font_weight": "bold"})
    reset = w.Button(description="reset e-stop", layout=w.Layout(height="80px"))
    state = w.HTML()

    def show() -> None:
        if _closed_note(driver, state, reopen):
            return
        s = driver.status()
        state.value = (f"<b style='color:{colour('fault')};font-size:20px'>E-STOP LATCHED</b><br>"
                       "stop frames, motors disabled: <i>reset e-stop</i> to drive again" if s.estop else
                       f"<b style='color:{colour('idle')};font-size:20px'>e-stop released</b>")

    def press(_: Any) -> None:
        if not driver.closed:
            driver.estop("e-stop button in the notebook")
        show()

    def release(_: Any) -> None:
        if not driver.closed:
            driver.reset()
        show()

    stop.on_click(press)
    reset.on_click(release)
    if status is not None:
        status.followers.append(show)
    show()
    return w.HBox([stop, reset, state], layout=w.Layout(align_items="center", grid_gap="12px"))


def jog_panel(driver: BaseDriver, hold: float = 1.0, max_speed: float = 0.3, max_omega: float = 1.0,
              reopen: str = REOPEN) -> tuple[Any, DeadMan]:
    """Sliders for vx, vy (m/s) and omega (rad/s) and a "hold to drive" button: moving a slider
    or pressing the button keeps the base driving for ``hold`` s (the dead-man); "release"
    stops it at once. On a closed driver they say so (and ``reopen``) below. Returns (widget,
    the DeadMan)."""
    import ipywidgets as w

    dm = DeadMan(driver, hold=hold)
    sl = {k: w.FloatSlider(value=0.0, min=-m, max=m, step=0.01, description=k, continuous_update=True)
          for k, m in (("vx", max_speed), ("vy", max_speed), ("omega", max_omega))}
    drive = w.Button(description=f"drive (renew, {hold:g} s)", button_style="success")
    release = w.Button(description="release", button_style="warning")

    note = w.HTML()

    def renew(*_: Any) -> None:
        if not _closed_note(driver, note, reopen):
            ok = dm.renew(sl["vx"].value, sl["vy"].value, sl["omega"].value)
            note.value = "" if ok else f"<b style='color:{colour('fault')}'>refused: {driver.status().fault}</b>"

    def let_go(_: Any) -> None:
        if not _closed_note(driver, note, reopen):
            dm.release()

    for s in sl.values():
        s.observe(renew, names="value")
    drive.on_click(renew)
    release.on_click(let_go)
    return w.VBox([*sl.values(), w.HBox([drive, release]), note]), dm


# --- Rerun: a run on the robot, live ----------------------------------------------------------------
class RobotRunLogger(Hook):
    """Logs every tick of a robot run to ``rec``: the robot on the field (odometry placed at
    ``start``; the true pose too when the source has one, an emulated robot), the camera image
    every ``image_every``-th frame, the scan around the robot's footprint and the command (robot
    frame), the wheel speeds and the base status."""

    def __init__(self, rec: rr.RecordingStream, layout: Any = None, start: Pose2 | None = None,
                 image_every: int = 3, robot_size: float = 0.45) -> None:
        self.rec, self.layout = rec, layout
        self.start_pose = start or (Pose2(layout.field.start_x, 0.0, 0.0) if layout is not None else Pose2(0.0, 0.0, 0.0))
        self.image_every = max(1, int(image_every))
        self.robot_size = robot_size
        self._frames = 0
        self._path = viz.PathLog(rec, f"{viz.FIELD}/odometry")
        self._truth = viz.PathLog(rec, f"{viz.FIELD}/truth", color=(120, 120, 120))
        self._stop = ""

    def start(self, info: Any) -> None:
        if self.layout is not None:
            viz.log_field(self.rec, self.layout)
        # The scan panel (robot frame) shows the robot at its origin, as the field panel does.
        viz.log_robot(self.rec, Pose2(0.0, 0.0, 0.0), self.robot_size, path=f"{viz.ROBOT}/robot", static=True)

    def step(self, step: Step) -> None:
        rec, t = self.rec, step.tick
        viz.set_frame(rec, t.index, t.time)
        if t.pose is not None:
            xy = self.start_pose.to_world(np.array([[t.pose.x, t.pose.y]]))[0]
            pose = Pose2(float(xy[0]), float(xy[1]), self.start_pose.theta + t.pose.theta)
            viz.log_robot(rec, pose, self.robot_size, path=f"{viz.FIELD}/robot")
            self._path.add(pose.x, pose.y)
        if isinstance(t.truth, Pose2):
            self._truth.add(t.truth.x, t.truth.y)
        if step.new_frame and t.frame is not None and not hasattr(t.frame.data, "ranges"):
            if self._frames % self.image_every == 0:
                rec.log(f"{viz.CAMERA}/image", rr.Image(t.frame.data, color_model="BGR").compress(jpeg_quality=75))
            self._frames += 1
        if step.result is not None:
            pts = step.result.scan.points()
            rec.log(f"{viz.ROBOT}/scan", rr.Points2D(pts, radii=0.02, colors=[[255, 0, 255]]))
        c = step.command
        rec.log(f"{viz.ROBOT}/command", rr.Arrows2D(origins=[[0.0, 0.0]], vectors=[[c.vx, c.vy]]))
        rec.log(f"{viz.PLOTS}/speed", rr.Scalars(c.speed))
        rec.log(f"{viz.PLOTS}/omega", rr.Scalars(c.omega))
        w = t.extras.get("wheel_speeds")
        if w is not None:
            rec.log(f"{viz.PLOTS}/wheel_speeds", rr.Scalars(np.asarray(w, dtype=float)))
        if "base_status" in t.extras:
            rec.log("base/status", rr.TextLog(str(t.extras["base_status"])))
        kind = "no frame yet" if step.result is None else step.result.stop
        if kind != self._stop:  # a stop begins or ends: its reason in the status log
            why = t.hold or ("" if step.result is None else step.result.problem) or kind
            rec.log("base/status", rr.TextLog(f"stop ({kind}): {why}" if kind else "driving again",
                                              level="WARN" if kind else "INFO"))
            self._stop = kind

    def end(self, summary: RunSummary) -> None:
        self.rec.log("base/status", rr.TextLog(f"run over: {summary.outcome} after {summary.ticks} ticks"))


def plot_pwm_fit(fit: Any, ax: Any = None) -> Any:
    """Measured wheel speed against PWM per channel, with the fitted line of each."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 3.5))
    pwm = np.abs(np.asarray(fit.pwm, dtype=float))
    grid = np.linspace(0.0, pwm.max(), 100)
    # Wheels that agree (an emulated base: exactly) draw on top of each other: each channel has
    # its own marker, smaller than the one before, and its own line style, so every one shows.
    n = fit.speed.shape[1]
    for c in range(n):
        (line,) = ax.plot(pwm, np.abs(fit.speed[:, c]), "osD^v"[c % 5], markersize=10 - 6 * c / max(n - 1, 1),
                          fillstyle="none", markeredgewidth=1.5, label=f"channel {c}")
        if np.isfinite(fit.scale[c]):
            ax.plot(grid, np.clip((grid - fit.offset[c]) / fit.scale[c], 0, None), ("-", "--", ":", "-.")[c % 4],
                    color=line.get_color(), lw=max(2.5 - 0.6 * c, 1.0),
                    label=f"fit: {fit.scale[c]:.2f} counts per rad/s, dead band {fit.offset[c]:.0f}")
    ax.set_xlabel("PWM counts")
    ax.set_ylabel("wheel speed (rad/s)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return ax
