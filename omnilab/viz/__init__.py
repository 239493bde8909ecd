"""Rerun logging: the only package of omnilab that imports rerun.

Algorithms never log; they return debug records, and functions here turn those records into
Rerun entities. Every function takes an explicit :class:`rerun.RecordingStream`.

Entity paths (later stages add beneath them):

- ``camera/...``  image space of the omni camera: ``camera/image``, masks, scan lines, markers.
- ``field/...``   the world frame seen from above (m): carpet lines, obstacles, goals, robot, path.
- ``robot/...``   the robot frame (m): scan points, windows, free areas, trajectories, forces.
- ``plots/...``   scalars on the timelines: timings, speeds, clearances, score terms.

Timelines: ``frame`` (sequence number of the camera/control frame) and ``sim_time`` (duration,
s, simulated or recorded time).

Submodules (``viz.camera``, ``viz.vision``, ``viz.planning``, ...) log one stage's records each.
"""

from __future__ import annotations

import os
import shutil
import sys
import uuid
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from omnilab.geometry import Pose2, box_corners
from omnilab.sim.field import PALETTE, FieldSpec, Layout
from omnilab.testing import is_headless

CAMERA = "camera"
FIELD = "field"
ROBOT = "robot"
PLOTS = "plots"

APP_ID = "omnilab"


def new_recording(name: str, path: str | Path | None = None, *, recording_id: str | None = None,
                  strict: bool = True) -> rr.RecordingStream:
    """A recording stream named ``name``; streamed to ``path`` (an ``.rrd``) when given.

    Strict mode is on by default so that a wrong archetype argument raises instead of warning.
    No viewer is ever spawned here.
    """
    rr.set_strict_mode(strict)
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id or f"{name}-{uuid.uuid4().hex[:8]}")
    rec.send_recording_name(name)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(path)
    return rec


def close(rec: rr.RecordingStream) -> None:
    """Flush and finish a recording, so that a file sink gets its footer and is complete."""
    rec.flush()
    rec.disconnect()


def _in_kernel() -> bool:
    try:
        from IPython import get_ipython
    except ImportError:
        return False
    shell = get_ipython()
    return shell is not None and shell.__class__.__name__ == "ZMQInteractiveShell"


def viewer_hint(path: str | Path) -> str:
    """How to open a recording with the viewer that is installed beside this Python."""
    rerun = Path(sys.executable).with_name("rerun")
    return f"{rerun if rerun.exists() else 'rerun'} {path}"


def notebook_recording(name: str, out_dir: str | Path = "out", blueprint: rrb.Blueprint | None = None,
                       height: int = 680, width: int | str = "auto") -> rr.RecordingStream:
    """The recording a notebook logs to.

    In JupyterLab the viewer is shown inline, with its assets served from the installed
    ``rerun-notebook`` package (``RERUN_NOTEBOOK_ASSET=serve-local``, no internet needed), and the
    data reaches it through a :class:`ViewerFeed`. Headless (outside a kernel, or
    :func:`omnilab.testing.is_headless`: the nbclient tests, ``OMNILAB_HEADLESS=1``) it writes
    ``out_dir/name.rrd`` instead, to open later with the viewer :func:`viewer_command` names.
    ``width`` "auto" is the cell's width (a fixed width wider than the cell is cut off on the right).
    Either way the blueprint's views are written to ``out_dir/name.views.json``
    (:mod:`omnilab.viz.views`: the tests check that every view got data, headless in the file,
    in the browser in the viewer).
    """
    interactive = _in_kernel() and not is_headless()
    path = Path(out_dir) / f"{name}.rrd"
    if blueprint is not None:
        from omnilab.viz.views import save_specs, view_specs

        path.parent.mkdir(parents=True, exist_ok=True)
        save_specs(view_specs(blueprint), path.with_suffix(".views.json"))
    if not interactive:
        rec = new_recording(name, path)
        if blueprint is not None:
            rec.send_blueprint(blueprint)
        print(f"Rerun recording: {path}  (open it with: {viewer_command()} {path})")
        return rec
    os.environ.setdefault("RERUN_NOTEBOOK_ASSET", "serve-local")
    from rerun.notebook import Viewer

    rec = new_recording(name)
    viewer = Viewer(width=width, height=height, use_global_recording=False)
    ViewerFeed(viewer._viewer).attach(rec)  # the widget (rerun-notebook 0.41): send_rrd, its "ready"
    if blueprint is not None:
        rec.send_blueprint(blueprint)
    viewer.display()
    return rec


class ViewerFeed:
    """Sends a recording to an inline viewer widget in few messages while the viewer loads.

    The widget is ready only once the kernel has read its "ready" message, which is after the cell
    that showed it (after the whole Run All). Until then rerun-notebook queues every payload of
    the recording's sink, one per chunk and flush (about 50 a second while trials log), and sends
    the queue in one burst when the viewer is ready; Jupyter's server drops iopub messages beyond
    1000 a second (``iopub_msg_rate_limit``, over a 3 s window), so a cell that logged for a minute
    lost everything after its first 3000 payloads (notebook 06 showed its first method of four).
    Here the payloads that arrive before "ready" are joined (an ``.rrd`` stream may follow another
    in one buffer) into messages of at most ``max_bytes``; once ready, each goes out as it comes.
    """

    def __init__(self, widget, max_bytes: int = 4 << 20) -> None:
        import threading

        self.widget = widget
        self.max_bytes = int(max_bytes)
        self.ready = False
        self.sent = 0  # messages sent to the widget
        self._pending: list[bytes] = []
        self._lock = threading.Lock()  # the sink calls from rerun's batcher thread
        widget.on_msg(self._on_msg)

    def attach(self, rec: rr.RecordingStream) -> None:
        """Make this feed the sink of ``rec``."""
        from rerun import bindings

        bindings.set_callback_sink(recording=rec.to_native(), callback=self)

    def __call__(self, data: bytes) -> None:
        with self._lock:
            if not self.ready:
                self._pending.append(bytes(data))
                return
            self._send(bytes(data))

    def _send(self, data: bytes) -> None:
        self.widget.send_rrd(data)
        self.sent += 1

    def _on_msg(self, _widget, content, _buffers) -> None:
        if content != "ready":
            return
        with self._lock:
            self.ready = True
            batch: list[bytes] = []
            size = 0
            for data in self._pending:
                if batch and size + len(data) > self.max_bytes:
                    self._send(b"".join(batch))
                    batch, size = [], 0
                batch.append(data)
                size += len(data)
            if batch:
                self._send(b"".join(batch))
            self._pending = []


def viewer_command() -> str:
    """How to start the Rerun viewer here: ``rerun`` when it is on PATH, else the ``rerun`` script
    next to this Python (``.venv/bin/rerun``, relative to the working directory when inside it),
    else ``python -m rerun``."""
    if shutil.which("rerun"):
        return "rerun"
    script = Path(sys.executable).parent / "rerun"
    if script.exists():
        try:
            return str(script.relative_to(Path.cwd()))
        except ValueError:
            return str(script)
    return f"{sys.executable} -m rerun"


def set_frame(rec: rr.RecordingStream, frame: int, sim_time: float | None = None) -> None:
    """Put the following logs at ``frame`` (and ``sim_time`` s, when given)."""
    rec.set_time("frame", sequence=int(frame))
    if sim_time is not None:
        rec.set_time("sim_time", duration=float(sim_time))


def rgb(name: str) -> tuple[int, int, int]:
    return PALETTE[name]


def log_field(rec: rr.RecordingStream, layout: Layout, root: str = FIELD, static: bool = True) -> None:
    """The field seen from above: carpet, painted lines, goals, obstacles, start and destination."""
    fs: FieldSpec = layout.field
    rec.log(f"{root}/carpet", rr.Boxes2D(centers=[[0, 0]], sizes=[[fs.carpet_length, fs.carpet_width]],
                                         colors=[rgb("carpet")], radii=0.03, draw_order=-10),
            static=static)
    marks = fs.markings()
    rec.log(f"{root}/lines", rr.LineStrips2D([m for _, m in marks], colors=[rgb(c) for c, _ in marks],
                                             radii=fs.line_width / 2, draw_order=-5), static=static)
    goals = fs.goal_boxes()
    rec.log(f"{root}/goals", rr.Boxes2D(centers=[g[1] for g in goals], sizes=[g[2] for g in goals],
                                        colors=[rgb(g[0]) for g in goals], radii=0.02), static=static)
    log_obstacles(rec, layout, f"{root}/obstacles", static=static)
    rec.log(f"{root}/targets", rr.Points2D([fs.start, fs.destination], radii=0.06,
                                           colors=[rgb("blue"), rgb("yellow")], labels=["start", "destination"]),
            static=static)


def log_obstacles(rec: rr.RecordingStream, layout: Layout, path: str, static: bool = True) -> None:
    corners = layout.corners()
    strips = [np.vstack([c, c[:1]]) for c in corners]
    rec.log(path, rr.LineStrips2D(strips, colors=[rgb("obstacle")] * len(strips), radii=0.015,
                                  labels=[f"obstacle {i}" for i in range(len(strips))]), static=static)


def log_robot(rec: rr.RecordingStream, pose: Pose2, size: float = 0.45, path: str = f"{FIELD}/robot",
              static: bool = False) -> None:
    """The robot's square footprint and its front direction at ``pose`` in the frame of ``path``
    (the world frame on the field); ``static``: at every time of every timeline (the robot at
    the origin of a robot-frame view)."""
    c = box_corners(pose.xy, np.array([size, size]), np.array([pose.theta]))[0]
    front = pose.xy + 0.35 * np.array([np.cos(pose.theta), np.sin(pose.theta)])
    rec.log(f"{path}/footprint", rr.LineStrips2D([np.vstack([c, c[:1]])], colors=[rgb("robot")], radii=0.01),
            static=static)
    rec.log(f"{path}/front", rr.Arrows2D(origins=[pose.xy], vectors=[front - pose.xy], colors=[[255, 255, 255]]),
            static=static)


class PathLog:
    """A path that grows by a point a tick, logged in pieces of at most ``piece`` points.

    Each tick logs only the piece being drawn (``ENTITY/k``, k = 0, 1, ...; each piece starts at
    the last point of the one before, so the line is unbroken). A finished piece keeps its last
    state, so the viewer at any time shows the path driven until then, while the bytes logged stay
    linear in the run's length: logging the whole path every tick is quadratic (a minute at 50 Hz
    would log 4.5 million points)."""

    def __init__(self, rec: rr.RecordingStream, entity: str, color: tuple[int, int, int] = (255, 140, 0),
                 piece: int = 100) -> None:
        if piece < 2:
            raise ValueError(f"PathLog: piece must hold at least 2 points, got {piece}")
        self.rec, self.entity, self.color, self.piece = rec, entity, color, piece
        self._points: list[tuple[float, float]] = []  # the piece being drawn (its first point is the last one's end)
        self._index = 0

    def add(self, x: float, y: float) -> None:
        if len(self._points) == self.piece:  # this piece is full: the next one starts where it ends
            self._points = self._points[-1:]
            self._index += 1
        self._points.append((float(x), float(y)))
        if len(self._points) >= 2:
            self.rec.log(f"{self.entity}/{self._index}",
                         rr.LineStrips2D([np.asarray(self._points)], colors=[self.color], radii=0.01))


def log_bgr_image(rec: rr.RecordingStream, image_bgr: NDArray[np.uint8], path: str = f"{CAMERA}/image") -> None:
    """A BGR frame (as OpenCV holds it) logged as an image."""
    rec.log(path, rr.Image(image_bgr, color_model="BGR"))


def field_view(name: str = "Field", origin: str = FIELD) -> rrb.Spatial2DView:
    return rrb.Spatial2DView(name=name, origin=origin)


def camera_view(name: str = "Camera", origin: str = CAMERA) -> rrb.Spatial2DView:
    return rrb.Spatial2DView(name=name, origin=origin)


def default_blueprint() -> rrb.Blueprint:
    """Camera image beside the field, plots underneath."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(camera_view(), field_view()),
            rrb.TimeSeriesView(name="Plots", origin=PLOTS),
            row_shares=[3, 1],
        ),
        collapse_panels=True,
    )


def recorded_entities(path: str | Path) -> dict[str, list[str]]:
    """Entity path -> component columns found in an ``.rrd`` (for tests and checks)."""
    from rerun.chunk import RrdReader

    store = RrdReader(str(path)).stream().collect()
    out: dict[str, list[str]] = {}
    for col in store.schema():
        entity = getattr(col, "entity_path", None)
        component = getattr(col, "component", None)
        if entity is not None and component is not None:
            out.setdefault(str(entity), []).append(str(component))
    return out
