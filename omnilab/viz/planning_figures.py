"""Static matplotlib figures that teach the DWA and the APF (notebooks 03 and 04).

- :func:`dynamic_window_figure`: the paper's Fig. 8 (velocity space V_s, admissible velocities
  V_a, dynamic window V_d, V_r and the objective on it) beside the candidate trajectories in the
  robot frame, coloured by score.
- :func:`potential_field_figure`: Khatib's force field over the challenge field (Eqs. 5.1-5.3),
  with local minima marked and, optionally, robot paths.
- :func:`apf_forces_figure`: the forces on the robot for one scan (robot frame), for either form.
- :class:`PlanTrace` (a run-loop hook for ``run_trial``) and :func:`apf_trace_figure`: the
  APF's force, turning angle and local-minimum / oscillation flags along a closed-loop run.

Every function returns the matplotlib Figure (nothing is shown or saved here).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from omnilab.loop import Hook, Step
from omnilab.planning.apf import APFParams, apf_protect, khatib_forces
from omnilab.planning.base import VelocityLimits
from omnilab.planning.dwa import DWADebug, DWAParams, dwa_plan, evaluate_samples, obstacle_points
from omnilab.scan import Scan
from omnilab.sim.field import Layout


def velocity_space(scan: Scan, goal_robot: NDArray[np.float64], dt: float, params: DWAParams,
                   limits: VelocityLimits, n_v: int = 41, n_omega: int = 81) -> dict[str, NDArray[Any]]:
    """V_s on an (n_v, n_omega) grid (differential: v in [0, max_speed], omega in +-max_omega)
    with the admissibility of Eq. 1 and dist per cell (for drawing Fig. 8)."""
    v = np.linspace(max(params.vx_min(limits), 0.0), limits.max_speed, n_v)
    w = np.linspace(-limits.max_omega, limits.max_omega, n_omega)
    vv, ww = np.meshgrid(v, w, indexing="ij")
    samples = np.stack([vv.ravel(), np.zeros(vv.size), ww.ravel()], axis=-1)
    terms = evaluate_samples(samples, obstacle_points(scan, params, limits), goal_robot, dt, params, limits)
    return {"v": v, "omega": w, "admissible": terms.admissible.reshape(vv.shape),
            "dist": terms.clearance.reshape(vv.shape)}


def _robot_axes(ax: Any, scan: Scan, goal_robot: NDArray[np.float64], extent: float) -> None:
    pts, bpts = scan.points(), scan.boundary_points()
    ax.scatter(pts[:, 0], pts[:, 1], s=6, c="k", label="obstacle lines")
    if len(bpts):
        ax.scatter(bpts[:, 0], bpts[:, 1], s=4, c="r", label="boundary lines")
    g = np.asarray(goal_robot, dtype=float)
    d = np.hypot(*g)
    tip = g if d <= extent else g / d * extent * 0.9
    ax.annotate("", xy=tip, xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "tab:green", "lw": 1.5})
    ax.text(*tip, " goal", color="tab:green")
    ax.set_xlim(-extent * 0.4, extent)
    ax.set_ylim(-extent * 0.7, extent * 0.7)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")


def dynamic_window_figure(scan: Scan, goal_robot: NDArray[np.float64], velocity_robot: NDArray[np.float64],
                          dt: float, params: DWAParams | None = None, limits: VelocityLimits | None = None,
                          debug: DWADebug | None = None) -> Any:
    """Fig. 8 (left: omega horizontal, v vertical; dark = not admissible, the box = V_d, colours =
    smoothed objective G on V_r, star = chosen) and the candidate trajectories (right)."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    params = (params or DWAParams()).replace(holonomic=False)
    limits = limits or VelocityLimits()
    if debug is None:
        _, debug = dwa_plan(scan, goal_robot, velocity_robot, dt, params, limits)
    vs = velocity_space(scan, goal_robot, dt, params, limits)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 5))
    dw = (vs["omega"][1] - vs["omega"][0]) / 2
    dv = (vs["v"][1] - vs["v"][0]) / 2
    ext = (vs["omega"][0] - dw, vs["omega"][-1] + dw, vs["v"][0] - dv, vs["v"][-1] + dv)
    ax.imshow(np.where(vs["admissible"], 0.92, 0.35), origin="lower", extent=ext, aspect="auto",
              cmap="gray", vmin=0, vmax=1)
    ok = debug.reachable
    sc = ax.scatter(debug.samples[ok, 2], debug.samples[ok, 0], c=debug.smoothed[ok], s=14, cmap="viridis")
    ax.scatter(debug.samples[~ok, 2], debug.samples[~ok, 0], marker="x", s=10, c="tab:red")
    w = debug.window
    ax.add_patch(Rectangle((w.lo[2], w.lo[0]), w.hi[2] - w.lo[2], w.hi[0] - w.lo[0], fill=False,
                           ec="tab:blue", lw=2, label="dynamic window $V_d$"))
    ax.plot(w.current[2], w.current[0], "o", c="tab:blue", label="current $(v_a, \\omega_a)$")
    if debug.chosen >= 0:
        c = debug.samples[debug.chosen]
        ax.plot(c[2], c[0], "*", c="tab:orange", ms=16, label="chosen")
    ax.set_xlabel("$\\omega$ (rad/s)")
    ax.set_ylabel("v (m/s)")
    ax.set_title("$V_s$ (all), $V_a$ (light: admissible), $V_r = V_s \\cap V_a \\cap V_d$")
    ax.legend(loc="lower left", fontsize=8)
    fig.colorbar(sc, ax=ax, label="G (smoothed objective)")
    look = params.look_ahead(limits)
    _robot_axes(ax2, scan, goal_robot, max(1.0, look + params.radius))
    full = debug.trajectories
    # each trajectory bold up to its first contact (arc length dist, a cross), faint beyond
    h = full.shape[1]
    travelled = np.hypot(debug.samples[:, 0], debug.samples[:, 1])[:, None] * params.predict_dt * np.arange(1, h + 1)
    hit = travelled > debug.terms.dist[:, None]
    free = full.copy()
    free[hit] = np.nan
    order = np.argsort(np.nan_to_num(debug.smoothed, nan=-np.inf))
    norm = plt.Normalize(np.nanmin(debug.smoothed) if ok.any() else 0, np.nanmax(debug.smoothed) if ok.any() else 1)
    cmap = plt.get_cmap("viridis")
    for i in order:
        colour = cmap(norm(debug.smoothed[i])) if ok[i] else "tab:red"
        ax2.plot(full[i, :, 0], full[i, :, 1], c=colour, lw=0.4, alpha=0.25)
        ax2.plot(free[i, :, 0], free[i, :, 1], c=colour, lw=1.0 if ok[i] else 0.5)
    first = np.argmax(hit, axis=1)
    ends = np.array([full[i, first[i], :2] for i in np.flatnonzero(hit.any(axis=1))]).reshape(-1, 2)
    ax2.plot(ends[:, 0], ends[:, 1], "x", c="k", ms=3, label="first contact")
    if debug.chosen >= 0:
        ax2.plot(full[debug.chosen, :, 0], full[debug.chosen, :, 1], c="tab:orange", lw=2.5, label="chosen")
    a = np.linspace(0, 2 * np.pi, 60)
    ax2.plot(params.radius * np.cos(a), params.radius * np.sin(a), c="tab:blue", lw=1, label="footprint")
    ax2.set_title(f"{params.predict_time:g} s trajectories, faint after contact, red: not admissible"
                  + (" - BRAKING" if debug.braking else ""))
    ax2.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return fig


def _field_outline(ax: Any, layout: Layout) -> None:
    from matplotlib.patches import Rectangle

    fs = layout.field
    ax.add_patch(Rectangle((-fs.carpet_length / 2, -fs.carpet_width / 2), fs.carpet_length, fs.carpet_width,
                           fc="#3c7a3c", ec="none", zorder=-3))
    for y in (-fs.boundary_y, fs.boundary_y):
        ax.plot([-fs.end_line_x, fs.end_line_x], [y, y], c="red", lw=2, zorder=-2)
    for c in layout.corners():
        ax.fill(c[:, 0], c[:, 1], c="k", zorder=2)
    ax.plot(*fs.start, "o", c="tab:blue", ms=8)
    ax.plot(*fs.destination, "o", c="gold", ms=8)
    ax.set_aspect("equal")
    ax.set_xlim(-fs.carpet_length / 2, fs.carpet_length / 2)
    ax.set_ylim(-fs.carpet_width / 2, fs.carpet_width / 2)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def field_forces(layout: Layout, goal_world: NDArray[np.float64], params: APFParams, xs: NDArray[np.float64], ys: NDArray[np.float64],
                 n_lines: int = 120, max_range: float = 4.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Khatib's force F (Eqs. 5.1-5.3) on a robot (heading +x) at each grid point of the field.

    ``xs`` (nx,), ``ys`` (ny,) world coordinates (m); returns forces (ny, nx, 2) m/s in the world
    frame (robot heading +x, so robot frame = world frame) and a (ny, nx) mask of local minima.
    Each point sees the exact scan :func:`omnilab.sim.field.exact_ranges` would give it; points
    inside an obstacle get NaN. (A teaching figure, not a hot path: one ray cast per point.)
    """
    from omnilab.geometry import Pose2, points_in_polygons
    from omnilab.scan import line_angles
    from omnilab.sim.field import exact_ranges

    xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    goal = np.asarray(goal_world, dtype=float).reshape(2)
    angles = line_angles(n_lines)
    forces = np.full((ys.size, xs.size, 2), np.nan)
    minima = np.zeros((ys.size, xs.size), dtype=bool)
    gx, gy = np.meshgrid(xs, ys)
    grid = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    inside = points_in_polygons(grid, layout.corners()).any(axis=1) if layout.n else np.zeros(len(grid), bool)
    for idx, (x, y) in enumerate(grid):
        if inside[idx]:
            continue
        pose = Pose2(float(x), float(y), 0.0)
        ranges, boundary = exact_ranges(layout, pose, angles, max_range)
        scan = Scan(angles=angles, ranges=ranges, boundary=boundary, max_range=max_range)
        debug = khatib_forces(goal - pose.xy, scan, params)
        i, j = divmod(idx, xs.size)
        forces[i, j] = debug.force
        minima[i, j] = debug.local_minimum
    return forces, minima


def potential_field_figure(layout: Layout, params: APFParams | None = None,
                           goal_world: NDArray[np.float64] | None = None, spacing: float = 0.15,
                           paths: Sequence[tuple[str, NDArray[np.float64]]] = ()) -> Any:
    """Unit arrows of Khatib's force F over the field (colour = |F| m/s), local minima as red
    dots, and optional robot paths ``(label, (T, 2) world xy)``."""
    import matplotlib.pyplot as plt

    params = params or APFParams()
    fs = layout.field
    goal = fs.destination if goal_world is None else np.asarray(goal_world, dtype=float)
    xs = np.arange(-fs.end_line_x + spacing / 2, fs.end_line_x, spacing)
    ys = np.arange(-fs.boundary_y + spacing / 2, fs.boundary_y, spacing)
    forces, minima = field_forces(layout, goal, params, xs, ys)
    mag = np.hypot(forces[..., 0], forces[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        u, v = forces[..., 0] / mag, forces[..., 1] / mag
    fig, ax = plt.subplots(figsize=(12, 6.5))
    _field_outline(ax, layout)
    gx, gy = np.meshgrid(xs, ys)
    q = ax.quiver(gx, gy, u, v, mag, cmap="plasma", scale=1 / (0.8 * spacing), scale_units="xy", width=0.0025)
    fig.colorbar(q, ax=ax, label="|F| (m/s)")
    if minima.any():
        ax.plot(gx[minima], gy[minima], "o", c="red", ms=5, label="local minimum (|F| small)")
    for label, xy in paths:
        xy = np.asarray(xy)
        ax.plot(xy[:, 0], xy[:, 1], lw=2, label=label)
    ax.set_title(f"APF force field (Eqs. 5.1-5.3): alpha {params.alpha:g}, beta {params.beta:g} 1/m^2, "
                 f"d_s {params.safe_distance:g} m")
    if minima.any() or paths:
        ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig


def apf_forces_figure(scan: Scan, goal_robot: NDArray[np.float64], params: APFParams | None = None,
                      v_new: NDArray[np.float64] | None = None, scale: float = 2.0) -> Any:
    """Forces on the robot (robot frame, arrows ``scale`` m per m/s): Khatib's (towards the goal)
    or, when ``v_new`` is given, the omnidirectional form of ``params.form`` protecting v_new."""
    import matplotlib.pyplot as plt

    params = params or APFParams()
    if v_new is None:
        dbg = khatib_forces(goal_robot, scan, params)
        title = "Khatib APF (Eqs. 5.1-5.3)"
    else:
        _, dbg = apf_protect(v_new, scan, params)
        title = f"apf_protect, form '{params.form}' (Eqs. 6-8)" if params.form == "paper" else \
            "apf_protect, the team's variant"
    fig, ax = plt.subplots(figsize=(6, 6))
    _robot_axes(ax, scan, goal_robot, 1.2)
    a = np.linspace(0, 2 * np.pi, 90)
    ax.plot(params.safe_distance * np.cos(a), params.safe_distance * np.sin(a), "--", c="tab:red", lw=1,
            label="safe distance $d_s$")
    rep = dbg.repulsors
    for d, f in zip(rep.directions * rep.distances[:, None], dbg.forces):
        ax.arrow(*d, *(f * scale), color="tab:red", width=0.004, length_includes_head=True)

    def arrow(vec: NDArray[np.float64], colour: str, label: str) -> None:
        ax.arrow(0, 0, *(vec * scale), color=colour, width=0.008, length_includes_head=True, label=label)

    arrow(dbg.attraction, "tab:green", "attraction")
    arrow(dbg.repulsion, "tab:red", "repulsion (sum)")
    arrow(dbg.force, "tab:purple", "F = resultant")
    flags = [n for n, on in (("LOCAL MINIMUM", dbg.local_minimum), ("oscillating", dbg.oscillating)) if on]
    ax.set_title(title + (" - " + ", ".join(flags) if flags else ""))
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return fig


class PlanTrace(Hook):
    """A run-loop hook collecting (time s, plan debug record) at every control tick: pass it in
    ``run_trial``'s ``hooks``."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.debugs: list[Any] = []

    def step(self, step: Step) -> None:
        if step.result is not None:
            self.times.append(float(step.tick.time))
            self.debugs.append(step.result.plan.debug)


def apf_trace_figure(trace: PlanTrace, title: str = "") -> Any:
    """|F| and clearance (top) and the turning angle of F from the attraction (bottom) along a run,
    with the steps flagged as local minimum (orange) and oscillating (red) shaded."""
    import matplotlib.pyplot as plt

    t = np.asarray(trace.times)
    d = trace.debugs
    force = np.array([np.hypot(*x.force) for x in d])
    clearance = np.array([x.clearance for x in d])
    turn = np.degrees([x.turn for x in d])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    a1.plot(t, force, label="|F| (m/s)")
    a1.plot(t, np.where(np.isfinite(clearance), clearance, np.nan), label="closest repulsor (m)")
    a1.legend(fontsize=8)
    a2.plot(t, turn, c="k", lw=1)
    a2.set_ylabel("turn of F (deg)")
    a2.set_xlabel("time (s)")
    for ax in (a1, a2):
        for flag, colour in (("local_minimum", "tab:orange"), ("oscillating", "tab:red")):
            on = np.array([bool(getattr(x, flag)) for x in d])
            if on.any():
                ax.fill_between(t, 0, 1, where=on, color=colour, alpha=0.25, transform=ax.get_xaxis_transform(),
                                label=flag.replace("_", " "))
    a2.legend(fontsize=8, loc="upper right")
    a1.set_title(title)
    fig.tight_layout()
    return fig
