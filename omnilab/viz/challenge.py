"""Rerun logging and figures of avoidance-challenge trials.

:class:`TrialLogger` logs every control tick of a trial (the robot on the field, its path, the
scan in the robot frame, the command, the camera frame every k-th time, and each stage's debug
record through the other viz submodules where they exist). Each trial can live under its own
entity roots (``field_spa/...``, ``robot_spa/...``) so that several methods sit side by side in one
blueprint (:func:`side_by_side_blueprint`). :func:`plot_trajectories` and
:func:`plot_success_rates` draw the paper's Fig. 26 and the success rates with their intervals
(matplotlib, PNG).
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import yaml

from omnilab import viz
from omnilab.loop import Hook, RunInfo, Step
from omnilab.planning.methods import METHOD_NAMES
from omnilab.planning.methods import method as method_entry
from omnilab.sim.field import Layout


def method_colour(name: str) -> tuple[int, int, int]:
    """The registry's colour of method ``name`` (orange for a planner it does not know)."""
    return method_entry(name).colour if name in METHOD_NAMES else (255, 140, 0)


def _optional(module: str, name: str) -> Any:
    """A logging function of another viz submodule, or None while it does not exist."""
    try:
        mod = importlib.import_module(f"omnilab.viz.{module}")
    except ImportError:
        return None
    return getattr(mod, name, None)


class TrialLogger(Hook):
    """A run-loop hook that logs a run to ``rec`` tick by tick (see :meth:`step`).

    ``suffix`` ("" or e.g. "_spa") is appended to the ``field``/``robot``/``camera``/``plots``
    roots; ``image_every`` logs the camera frame (JPEG) every k-th new frame only and the vision
    masks every ``mask_every * image_every``-th (they are uncompressed), to keep the recording
    small; scan lines, scan points and the planner's debug are logged at every tick. The field,
    the method's colour, the calibration (to draw SPA's windows over the camera image) and the
    run's effective configuration come from the :class:`~omnilab.loop.RunInfo` at the start.
    ``debug=False`` leaves out the planner's debug records (windows, candidate arcs, forces) and
    the robot-frame views (scan, boundary, command): a side-by-side comparison of paths on the
    field stays small enough for a live notebook viewer.
    """

    def __init__(self, rec: rr.RecordingStream, suffix: str = "", image_every: int = 1,
                 robot_size: float = 0.45, jpeg_quality: int = 80, mask_every: int = 5,
                 debug: bool = True) -> None:
        self.rec = rec
        self.debug = bool(debug)
        self.field = viz.FIELD + suffix
        self.robot = viz.ROBOT + suffix
        self.camera = viz.CAMERA + suffix
        self.plots = viz.PLOTS + suffix
        self.image_every = max(1, int(image_every))
        self.mask_every = max(1, int(mask_every)) * self.image_every
        self.robot_size = robot_size
        self.jpeg_quality = jpeg_quality
        self.method = ""
        self.colour = method_colour("")
        self.cal = None
        self._frames = 0
        self._path = viz.PathLog(rec, f"{self.field}/path", color=self.colour)  # again at start(), in the run's colour
        self._log_vision = _optional("vision", "log_vision")
        self._log_plan = _optional("planning", "log_plan_result")
        self._log_spa = _optional("idwa", "log_spa")

    def start(self, info: RunInfo) -> None:
        rec = self.rec
        self.method = info.method
        self.colour = method_colour(info.method)
        self._path = viz.PathLog(rec, f"{self.field}/path", color=self.colour)
        self.cal = info.calibration
        # The speed in the path's colour, named by the run (the side-by-side plots tell runs apart).
        name = self.plots.removeprefix(viz.PLOTS).strip("_") or info.method or "run"
        rec.log(f"{self.plots}/speed", rr.SeriesLines(colors=[self.colour], names=[f"{name} speed"]), static=True)
        if info.layout is not None:
            viz.log_field(rec, info.layout, root=self.field)
        if info.config:
            text = (f"**{info.method}** ({info.source}), configuration `{info.config_hash}`\n\n"
                    f"```yaml\n{yaml.safe_dump(dict(info.config), sort_keys=False)}```")
            rec.log(f"{self.field}/config", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
        log_classes = _optional("vision", "log_mask_classes")
        if log_classes is not None:
            log_classes(rec, f"{self.camera}/masks")

    def step(self, step: Step) -> None:
        """One control tick of the run loop."""
        rec, tick = self.rec, step.tick
        pose = tick.truth if tick.truth is not None else tick.pose
        viz.set_frame(rec, tick.index, tick.time)
        if pose is not None:
            self._path.add(pose.x, pose.y)
            viz.log_robot(rec, pose, self.robot_size, path=f"{self.field}/robot")
        res = step.result
        frame_no = -1
        if step.new_frame and not hasattr(tick.frame.data, "ranges"):  # a camera image, not a Scan
            frame_no = self._frames
            if frame_no % self.image_every == 0:
                rec.log(f"{self.camera}/image",
                        rr.Image(tick.frame.data, color_model="BGR").compress(jpeg_quality=self.jpeg_quality))
            self._frames += 1
        if res is None:
            return
        scan = res.scan
        pts = scan.points()
        if self.debug and (res.vision is None or self._log_vision is None):  # else viz.vision logs them
            rec.log(f"{self.robot}/scan", rr.Points2D(pts, radii=0.02, colors=[[255, 0, 255]]))
            rec.log(f"{self.robot}/boundary", rr.Points2D(scan.boundary_points(), radii=0.015,
                                                          colors=[viz.rgb("red")]))
        if len(pts) and pose is not None:
            rec.log(f"{self.field}/scan", rr.Points2D(pose.to_world(pts), radii=0.02,
                                                      colors=[[255, 60, 60]]))
        c = step.command
        if self.debug:
            rec.log(f"{self.robot}/command", rr.Arrows2D(origins=[[0.0, 0.0]], vectors=[[c.vx, c.vy]],
                                                         colors=[self.colour]))
        rec.log(f"{self.plots}/speed", rr.Scalars(c.speed))
        rec.log(f"{self.plots}/omega", rr.Scalars(c.omega))
        near, _ = scan.nearest()
        if np.isfinite(near):
            rec.log(f"{self.plots}/nearest_obstacle", rr.Scalars(near))
        if res.vision is not None and step.new_frame and self._log_vision is not None:
            self._log_vision(rec, res.vision, None, camera=self.camera, robot=self.robot,
                             masks=frame_no >= 0 and frame_no % self.mask_every == 0)
        debug = res.plan.debug
        if not self.debug:
            return
        if self._log_spa is not None and type(debug).__name__ == "ProtectedDebug":
            # SPA / DWA+APF: windows, free areas, DWA samples and APF forces (viz.idwa).
            self._log_spa(rec, debug, root=self.robot, cal=self.cal, camera=self.camera)
        elif self._log_plan is not None:
            self._log_plan(rec, res.plan, root=self.robot)

    def log_result(self, result: Any) -> None:
        """The trial's end: outcome, metrics (as a markdown note) and the contacts."""
        rec = self.rec
        m = result.metrics
        text = (f"**{result.method}** ({result.perception}), seed {result.seed}: **{result.outcome}**\n\n"
                f"time {m.time:.2f} s, path {m.path_length:.2f} m, efficiency {m.path_efficiency:.2f} "
                f"({m.efficiency_word}), turning {m.turning_per_m:.2f} rad/m "
                f"({m.stability_word}), min clearance {m.min_clearance:.3f} m, contacts {m.contacts}")
        rec.log(f"{self.field}/result", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))
        if result.contacts:
            rec.log(f"{self.field}/contacts", rr.Points2D([c.point for c in result.contacts], radii=0.05,
                                                          colors=[[255, 0, 0]]))


def annulus_strips(cal: Any, n: int = 181) -> list[np.ndarray]:
    """The usable annulus of ``cal`` as two closed circles (inner, outer) in pixels."""
    t = np.linspace(0.0, 2 * np.pi, n)
    ring = np.column_stack([np.cos(t), np.sin(t)])
    return [np.array([cal.cx, cal.cy]) + r * ring for r in (cal.inner_radius_px, cal.outer_radius_px)]


def log_calibration_scene(rec: rr.RecordingStream, image_bgr: np.ndarray, fit: Any,
                          markers_robot: np.ndarray, root: str = "calibration") -> None:
    """The marker scene, the detected markers, where the fitted model puts the known ones, and
    the fitted annulus, under ``root/`` (static: the calibration precedes the run). The fitted
    annulus is also drawn over the camera frames (``camera/calibration``)."""
    from omnilab.camera.fit import detect_markers

    rec.log(f"{root}/image", rr.Image(image_bgr, color_model="BGR"), static=True)
    cal = fit.calibration
    detected = detect_markers(image_bgr, cal)
    rec.log(f"{root}/markers/detected", rr.Points2D(np.asarray(detected).reshape(-1, 2), radii=2.5,
                                                    colors=[[255, 40, 40]]), static=True)
    px = cal.floor_to_pixel(np.asarray(markers_robot, dtype=float))
    ok = np.isfinite(px).all(axis=1)
    rec.log(f"{root}/markers/predicted", rr.Points2D(px[ok], radii=1.2, colors=[[255, 255, 255]]), static=True)
    rec.log(f"{root}/annulus", rr.LineStrips2D(annulus_strips(cal), colors=[[0, 255, 255]], radii=0.6,
                                               labels=["inner (body)", "outer (rim)"]), static=True)
    rec.log(f"{root}/summary", rr.TextDocument(fit.summary()), static=True)
    log_annulus = _optional("calibration", "log_annulus")
    if log_annulus is not None:
        log_annulus(rec, cal)  # camera/calibration/...: over the trial's camera frames


def side_by_side_blueprint(methods: Sequence[str]) -> rrb.Blueprint:
    """One field view per method (entity roots ``field_<method>``), plots underneath."""
    views = [rrb.Spatial2DView(name=m, origin=f"{viz.FIELD}_{m}") for m in methods]
    return rrb.Blueprint(
        rrb.Vertical(rrb.Grid(*views), rrb.TimeSeriesView(name="Speeds", origin="/"), row_shares=[3, 1]),
        collapse_panels=True,
    )


def demo_blueprint() -> rrb.Blueprint:
    """The main job: camera beside the field, the robot frame, plots."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(viz.camera_view(), viz.field_view(),
                           rrb.Spatial2DView(name="Robot frame", origin=viz.ROBOT)),
            rrb.Horizontal(rrb.Spatial2DView(name="Calibration", origin="calibration"),
                           rrb.TimeSeriesView(name="Plots", origin=viz.PLOTS)),
            row_shares=[3, 2],
        ),
        collapse_panels=True,
    )


# --- matplotlib figures --------------------------------------------------------------------------


def _field_axes(ax: Any, layout: Layout) -> None:
    from matplotlib.patches import Polygon, Rectangle

    fs = layout.field
    ax.add_patch(Rectangle((-fs.carpet_length / 2, -fs.carpet_width / 2), fs.carpet_length, fs.carpet_width,
                           color=np.array(viz.rgb("carpet")) / 255, zorder=0))
    for colour, line in fs.markings():
        ax.plot(line[:, 0], line[:, 1], color=np.array(viz.rgb(colour)) / 255, lw=1.5, zorder=1)
    for colour, centre, size, _ in fs.goal_boxes():
        ax.add_patch(Rectangle(tuple(centre - size / 2), size[0], size[1], color=np.array(viz.rgb(colour)) / 255))
    for c in layout.corners():
        ax.add_patch(Polygon(c, closed=True, color="black", zorder=2))
    ax.plot(*fs.start, "o", color="tab:blue", zorder=3)
    ax.plot(*fs.destination, "*", color="gold", ms=12, zorder=3)
    ax.set_aspect("equal")
    ax.set_xlim(-fs.carpet_length / 2, fs.carpet_length / 2)
    ax.set_ylim(-fs.carpet_width / 2, fs.carpet_width / 2)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def trajectory_figure(results: Sequence[Any], title: str | None = None,
                      labels: Sequence[str] | None = None) -> Any:
    """The paper's Fig. 26: every result's path on the (shared) layout of the first one. Each path
    is drawn in its method's colour; runs of the same method (one parameter changed, say) each
    get a colour of their own, and ``labels`` names them in the legend (default: the method)."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    from omnilab.geometry import box_corners

    fig, ax = plt.subplots(figsize=(9, 6.5))
    if not results:
        return fig
    if labels is not None and len(labels) != len(results):
        raise ValueError(f"{len(labels)} labels for {len(results)} results")
    _field_axes(ax, results[0].layout)
    seen: set[str] = set()
    repeats = ("#17becf", "#2ca02c", "#000000", "#8c564b")  # none of them a method's colour
    for i, r in enumerate(results):
        col = np.array(method_colour(r.method)) / 255 if r.method not in seen else repeats[i % len(repeats)]
        seen.add(r.method)
        name = labels[i] if labels is not None else r.method
        ax.plot(r.poses[:, 0], r.poses[:, 1], color=col, lw=2, zorder=4,
                label=f"{name}: {r.outcome}, {r.metrics.time:.1f} s, {r.metrics.path_length:.2f} m")
        end = box_corners(r.poses[-1, :2], np.array([0.45, 0.45]), np.array([r.poses[-1, 2]]))[0]
        ax.add_patch(Polygon(end, closed=True, fill=False, ec=col, lw=1.5, zorder=5))
        for c in r.contacts:
            ax.plot(c.point[0], c.point[1], "x", color="red", ms=10, mew=3, zorder=6)
    ax.legend(loc="lower center", fontsize=8, bbox_to_anchor=(0.5, 1.0), ncol=2)
    ax.set_title(title or f"layout seed {results[0].seed}, {results[0].perception} perception", pad=40)
    fig.tight_layout()
    return fig


def _caption(fig: Any, cfg: Any) -> None:
    """The configuration's hash and the software version under a figure (so a PNG can be rerun)."""
    from omnilab import __version__
    from omnilab.runfile import config_hash

    fig.text(0.01, 0.005, f"omnilab {__version__}, configuration {config_hash(cfg)}", fontsize=7,
             color="grey", ha="left", va="bottom")


def plot_trajectories(results: Sequence[Any], path: str | Path, title: str | None = None) -> Path:
    """Save :func:`trajectory_figure` as a PNG (captioned with the first trial's configuration)."""
    import matplotlib.pyplot as plt

    fig = trajectory_figure(results, title)
    if results:
        _caption(fig, results[0].config)
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def success_figure(table: Any) -> Any:
    """Success rates with their 95 % Wilson intervals, beside the paper's (n = 20, with the
    interval that n allows)."""
    import matplotlib.pyplot as plt

    from omnilab.table2 import label, paper_row

    fig, ax = plt.subplots(figsize=(6.5, 4))
    x = np.arange(len(table.rows))
    rate = np.array([r.success_rate for r in table.rows])
    err = np.array([[r.success_rate - r.success_lo for r in table.rows],
                    [r.success_hi - r.success_rate for r in table.rows]])
    ax.bar(x - 0.18, 100 * rate, 0.36, yerr=100 * err, capsize=4, label=f"ours ({table.perception}, "
           f"n={table.rows[0].n if table.rows else 0})", color=[np.array(method_colour(r.method)) / 255 for r in table.rows])
    paper = [paper_row(r.method) for r in table.rows]
    from omnilab.table2 import wilson_interval

    p_rate = np.array([p.success_rate if p else 0.0 for p in paper])
    p_ci = np.array([wilson_interval(round(20 * r), 20) for r in p_rate])
    ax.bar(x + 0.18, 100 * p_rate, 0.36, yerr=100 * np.array([p_rate - p_ci[:, 0], p_ci[:, 1] - p_rate]),
           capsize=4, label="paper (n=20)", color="lightgrey", edgecolor="black")
    ax.set_xticks(x, [label(r.method) for r in table.rows])
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_success_rates(table: Any, path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    fig = success_figure(table)
    _caption(fig, table.config)
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def table2_figures(table: Any, out_dir: str | Path, stem: str = "table2") -> dict[str, Path]:
    """The table's two figures into ``out_dir``: the methods' paths on its first layout (the
    paper's Fig. 26; those trials are run again here, which costs a few seconds) and the
    success rates."""
    from omnilab.sim.trial import run_methods

    out = Path(out_dir)
    paths = {"success": plot_success_rates(table, out / f"{stem}_{table.perception}_success.png")}
    if table.seeds:
        runs = run_methods(table.config.with_seed(table.seeds[0]), [r.method for r in table.rows])
        paths["trajectories"] = plot_trajectories(list(runs.values()),
                                                  out / f"{stem}_{table.perception}_trajectories.png")
    return paths


def speed_curve_figure(points: Sequence[tuple[float, Any]]) -> Any:
    """Table 2 over the speed: success rate with its 95 % Wilson interval, mean time and mean path
    length of the successes against the speed (m/s), one line a method in the registry's colour.
    ``points`` is (speed, table) in increasing speed (:func:`omnilab.table2.speed_points`)."""
    import matplotlib.pyplot as plt

    from omnilab.table2 import label

    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6))
    if not points:
        return fig
    speeds = np.array([v for v, _ in points])
    for m in [r.method for r in points[0][1].rows]:
        rows = [t.row(m) for _, t in points]
        col = np.array(method_colour(m)) / 255
        rate = np.array([r.success_rate for r in rows])
        err = np.array([[r.success_rate - r.success_lo for r in rows], [r.success_hi - r.success_rate for r in rows]])
        axes[0].errorbar(speeds, 100 * rate, yerr=100 * err, color=col, marker="o", ms=4, capsize=3, label=label(m))
        for ax, name in ((axes[1], "time_mean"), (axes[2], "distance_mean")):
            y = np.array([getattr(r, name) if r.successes else np.nan for r in rows])
            ax.plot(speeds, y, color=col, marker="o", ms=4, label=label(m))
    n = points[0][1].rows[0].n if points[0][1].rows else 0
    axes[0].set_ylabel(f"success (%), 95 % interval, n={n}")
    axes[0].set_ylim(0, 105)
    axes[1].set_ylabel("mean time of the successes (s)")
    axes[2].set_ylabel("mean path of the successes (m)")
    for ax in axes:
        ax.set_xlabel("speed (m/s)")
        ax.set_xticks(speeds)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    lim = points[0][1].config.limits
    fig.suptitle(f"{points[0][1].perception} perception; base: {lim.max_accel:g} m/s^2, "
                 f"{lim.max_omega:g} rad/s, {lim.max_alpha:g} rad/s^2", fontsize=9)
    fig.tight_layout(rect=(0, 0.03, 1, 1))  # room for the caption
    return fig


def plot_speed_curve(points: Sequence[tuple[float, Any]], path: str | Path, dpi: int = 80) -> Path:
    """Save :func:`speed_curve_figure` as a PNG (captioned with the first table's configuration)."""
    import matplotlib.pyplot as plt

    fig = speed_curve_figure(points)
    if points:
        _caption(fig, points[0][1].config)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
