"""Rerun logging and matplotlib figures of the improved DWA and SPA (the paper's Figs. 16-21).

Entity paths (``root`` defaults to ``robot``: robot frame, m; ``camera`` image space, px):

- ``robot/idwa/window1``, ``robot/idwa/window2``: the two dynamic windows as sector outlines,
  named near their arcs on the side away from theta_V (``robot/idwa/window_names``).
- ``robot/idwa/blocked``: the blocked scan lines of window II (from the robot to the obstacle).
- ``robot/idwa/areas_I``, ``robot/idwa/areas_II``: every free area as an arc at its window's
  distance, coloured by choice (green chosen, yellow wide enough, grey refused), labelled with
  its chord width; ``robot/idwa/chords_*`` the chords of Eq. 11.
- ``robot/idwa/theta_V``, ``robot/idwa/theta_Vnew``: the headings as arrows (target direction,
  Eq. 14's heading), named at their tips (``robot/idwa/heading_names``); ``robot/idwa/v_desired``
  the IDWA's decided velocity (Eq. 9) and
  ``robot/idwa/command`` the command that was sent (for SPA: after the APF protection, the
  velocity window and the limits), both drawn 4x.
- ``camera/idwa/window1``, ``camera/idwa/window2``, ``camera/idwa/heading``: the same sectors
  drawn over the camera image through ``cal.floor_to_pixel`` (when a calibration is given).
- ``plots/idwa/...``: theta_V, theta_Vnew, theta_min, D_R (deg, m), speed, the chosen width,
  the number of areas, deflected, fallback.

The matplotlib functions draw the same records for the notebook.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from omnilab.planning.idwa import FreeArea, IDWADebug, WindowResult
from omnilab.planning.spa import ProtectedDebug
from omnilab.scan import Scan
from omnilab.viz import CAMERA, PLOTS, ROBOT

Array = NDArray[np.float64]

CHOSEN = (40, 200, 80)
WIDE = (230, 200, 40)
REFUSED = (130, 130, 130)
WINDOW_COLOURS = ((80, 160, 255), (255, 120, 40))  # window I, window II
THETA_V = (80, 160, 255)
THETA_VNEW = (255, 120, 40)
COMMAND = (255, 255, 255)


def sector_outline(center: float, half: float, distance: float, n: int = 41) -> Array:
    """(n + 2, 2) m: the closed outline of a sector (robot at the origin) in the robot frame."""
    a = center + np.linspace(-half, half, n)
    arc = distance * np.stack([np.cos(a), np.sin(a)], axis=-1)
    return np.vstack([[0.0, 0.0], arc, [0.0, 0.0]])


def area_arc(area: FreeArea, distance: float, res: float, n: int = 24,
             window: WindowResult | None = None) -> Array:
    """(n, 2) m: the arc spanned by an area's free lines at ``distance`` (within the window's
    sector when ``window`` is given)."""
    lo, hi = -0.5 * res, (area.n_lines - 0.5) * res
    if window is not None:
        mid = 0.5 * (area.n_lines - 1) * res
        c_rel = (window.center - area.first_angle - mid + np.pi) % (2 * np.pi) - np.pi + mid
        lo, hi = max(lo, c_rel - window.half_sector), min(hi, c_rel + window.half_sector)
        hi = max(hi, lo)
    a = area.first_angle + np.linspace(lo, hi, n)
    return distance * np.stack([np.cos(a), np.sin(a)], axis=-1)


def area_colour(window: WindowResult, i: int) -> tuple[int, int, int]:
    if i == window.chosen:
        return CHOSEN
    return WIDE if window.areas[i].wide_enough else REFUSED


def _unit(angle: float) -> Array:
    return np.array([np.cos(angle), np.sin(angle)])


def _far_edge(window: WindowResult, angle: float) -> float:
    """rad: the edge of ``window``'s sector angularly farther from ``angle``."""
    edges = (window.center - window.half_sector, window.center + window.half_sector)
    return max(edges, key=lambda e: abs((e - angle + np.pi) % (2 * np.pi) - np.pi))


def _plots_root(root: str) -> str:
    return PLOTS + root[len(ROBOT):] if root.startswith(ROBOT) else f"{root}/plots"


def log_idwa(rec: rr.RecordingStream, debug: IDWADebug, command: Array | None = None, root: str = ROBOT,
             plots: str | None = None, cal: Any = None, camera: str = CAMERA, arrow_length: float = 1.5) -> None:
    """One IDWA step (see the module docstring for the entities); ``command`` (3,) what was sent
    (not logged when None)."""
    plots = plots or _plots_root(root)
    base = f"{root}/idwa"
    n = debug.effective_ranges.shape[0]
    res = 2 * np.pi / n
    angles = np.asarray(debug.window2.blocked.nonzero()[0], dtype=float) * res
    windows = (debug.window1, debug.window2)
    for k, w in enumerate(windows):
        outline = sector_outline(w.center, w.half_sector, w.distance)
        rec.log(f"{base}/window{k + 1}", rr.LineStrips2D([outline], colors=[WINDOW_COLOURS[k]], radii=0.006))
        if cal is not None:
            px = cal.floor_to_pixel(outline)
            rec.log(f"{camera}/idwa/window{k + 1}", rr.LineStrips2D([px], colors=[WINDOW_COLOURS[k]], radii=1.0))
        arcs = [area_arc(a, w.distance, res, window=w) for a in w.areas]
        colours = [area_colour(w, i) for i in range(len(w.areas))]
        labels = [f"{a.width:.2f} m" if np.isfinite(a.width) else "open" for a in w.areas]
        rec.log(f"{base}/areas_{w.name}", rr.LineStrips2D(arcs, colors=colours, radii=0.02, labels=labels))
        chords = [a.chord for a in w.areas if np.all(np.isfinite(a.chord))]
        rec.log(f"{base}/chords_{w.name}", rr.LineStrips2D(chords, colors=[WIDE] * len(chords), radii=0.005))
    d = debug.effective_ranges
    blocked_d = np.minimum(d[debug.window2.blocked], debug.window2.distance)
    ends = blocked_d[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    rec.log(f"{base}/blocked", rr.LineStrips2D([np.vstack([[0.0, 0.0], e]) for e in ends],
                                               colors=[[200, 50, 50]] * len(ends), radii=0.003))
    # Each window is named on the side of its sector away from theta_V, near the arc (a strip's
    # own label sits at the mean of its points: on the sector's centre line, where theta_V ends).
    rec.log(f"{base}/window_names", rr.Points2D(
        [0.85 * w.distance * _unit(_far_edge(w, debug.theta_V)) for w in windows], radii=0.02,
        colors=list(WINDOW_COLOURS), labels=[f"window {w.name}: {w.distance:.2f} m" for w in windows]))
    o = [[0.0, 0.0]]
    # The heading arrows end between window II and window I, theta_V beyond theta_Vnew, and are
    # named at their tips (an arrow's own label sits at its middle, on window II's labels).
    tips = [1.3 * arrow_length * _unit(debug.theta_V), arrow_length * _unit(debug.theta_Vnew)]
    rec.log(f"{base}/theta_V", rr.Arrows2D(origins=o, vectors=[tips[0]], colors=[THETA_V]))
    rec.log(f"{base}/theta_Vnew", rr.Arrows2D(origins=o, vectors=[tips[1]], colors=[THETA_VNEW]))
    rec.log(f"{base}/heading_names", rr.Points2D(tips, radii=0.03, colors=[THETA_V, THETA_VNEW],
                                                 labels=["theta_V", "theta_Vnew"]))
    rec.log(f"{base}/v_desired", rr.Arrows2D(origins=o, vectors=[4.0 * debug.v_desired], colors=[THETA_VNEW]))
    if command is not None:
        rec.log(f"{base}/command", rr.Arrows2D(origins=o, vectors=[4.0 * np.asarray(command)[:2]], colors=[COMMAND]))
    if cal is not None:
        ray = np.array([[0.25 * np.cos(debug.theta_Vnew), 0.25 * np.sin(debug.theta_Vnew)],
                        [1.5 * np.cos(debug.theta_Vnew), 1.5 * np.sin(debug.theta_Vnew)]])
        rec.log(f"{camera}/idwa/heading", rr.LineStrips2D([cal.floor_to_pixel(ray)], colors=[THETA_VNEW], radii=1.5))
    for name, value in (("theta_V", np.degrees(debug.theta_V)), ("theta_Vnew", np.degrees(debug.theta_Vnew)),
                        ("theta_min", np.degrees(debug.theta_min)), ("D_R", debug.D_R),
                        ("speed", debug.speed), ("deflected", float(debug.deflected)),
                        ("fallback", float(bool(debug.fallback))),
                        ("areas_I", float(len(debug.window1.areas))), ("areas_II", float(len(debug.window2.areas)))):
        if np.isfinite(value):
            rec.log(f"{plots}/idwa/{name}", rr.Scalars(float(value)))
    w2 = debug.window2
    if w2.chosen >= 0 and np.isfinite(w2.areas[w2.chosen].width):
        rec.log(f"{plots}/idwa/width_chosen", rr.Scalars(float(w2.areas[w2.chosen].width)))


def log_spa(rec: rr.RecordingStream, debug: ProtectedDebug, root: str = ROBOT, plots: str | None = None,
            cal: Any = None, camera: str = CAMERA, safe_distance: float | None = None) -> None:
    """One SPA (or DWA + APF) step: the proposing planner's record and the APF's forces."""
    from omnilab.planning.dwa import DWADebug
    from omnilab.viz.planning import log_apf, log_dwa

    plots = plots or _plots_root(root)
    if isinstance(debug.inner, IDWADebug):
        log_idwa(rec, debug.inner, debug.command, root, plots, cal, camera)
    elif isinstance(debug.inner, DWADebug):
        log_dwa(rec, debug.inner, root, plots)
    log_apf(rec, debug.apf, root, plots, safe_distance=safe_distance)
    rec.log(f"{root}/spa/v_new", rr.Arrows2D(origins=[[0.0, 0.0]], vectors=[4.0 * debug.v_new],
                                            colors=[THETA_VNEW]))
    rec.log(f"{root}/spa/command", rr.Arrows2D(origins=[[0.0, 0.0]], vectors=[4.0 * debug.command[:2]],
                                              colors=[COMMAND]))
    turn = np.degrees(np.arctan2(debug.command[1], debug.command[0]) - np.arctan2(debug.v_new[1], debug.v_new[0]))
    rec.log(f"{plots}/spa/apf_turn_deg", rr.Scalars(float((turn + 180.0) % 360.0 - 180.0)))


# ----------------------------------------------------------------------------- matplotlib


def _ax(ax: Any, size: float = 5.0) -> Any:
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(size, size))
    ax.set_aspect("equal")
    return ax


def _rgb(c: tuple[int, int, int]) -> tuple[float, float, float]:
    return (c[0] / 255, c[1] / 255, c[2] / 255)


def draw_robot(ax: Any, half: float = 0.225) -> None:
    sq = half * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1], [1, 1]])
    ax.plot(sq[:, 0], sq[:, 1], color="0.4", lw=1)
    ax.annotate("", xy=(0.3, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "0.4"})


def draw_scan(ax: Any, scan: Scan, extent: float = 3.0) -> None:
    """Obstacle points (black) and boundary points (red) of a scan, robot frame."""
    p = scan.points()
    ax.scatter(p[:, 0], p[:, 1], s=8, color="k", label="obstacle lines")
    b = scan.boundary_points()
    if len(b):
        ax.scatter(b[:, 0], b[:, 1], s=6, color="tab:red", label="boundary lines")
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")


def draw_window(ax: Any, window: WindowResult, res: float, colour: tuple[int, int, int],
                label_widths: bool = True) -> None:
    """A window's sector, its blocked lines' reach, its free areas (by choice) and their chords."""
    o = sector_outline(window.center, window.half_sector, window.distance)
    ax.plot(o[:, 0], o[:, 1], color=_rgb(colour), lw=1.2, label=f"window {window.name} ({window.distance:.2f} m)")
    for i, a in enumerate(window.areas):
        arc = area_arc(a, window.distance, res, window=window)
        ax.plot(arc[:, 0], arc[:, 1], color=_rgb(area_colour(window, i)), lw=5, alpha=0.8, solid_capstyle="butt")
        if np.all(np.isfinite(a.chord)):
            ax.plot(a.chord[:, 0], a.chord[:, 1], "--", color=_rgb(area_colour(window, i)), lw=1)
            if label_widths:
                m = a.chord.mean(axis=0)
                ax.text(m[0], m[1], f"W={a.width:.2f} m", fontsize=8, ha="center", va="bottom")


def draw_headings(ax: Any, debug: IDWADebug, length: float = 1.2) -> None:
    for angle, colour, name in ((debug.theta_V, THETA_V, "theta_V (target)"),
                                (debug.window1.heading, WINDOW_COLOURS[0], "window I heading"),
                                (debug.theta_Vnew, THETA_VNEW, "theta_Vnew (final)")):
        u = length * _unit(angle)
        ax.annotate("", xy=(u[0], u[1]), xytext=(0, 0),
                    arrowprops={"arrowstyle": "-|>", "color": _rgb(colour), "lw": 2})
        ax.plot([], [], color=_rgb(colour), lw=2, label=f"{name}: {np.degrees(angle):.1f} deg")


def plot_velocity_conversion(theta: float, v: float, ax: Any = None) -> Any:
    """Fig. 16: the decision (theta, v) and its robot-frame components (Eq. 9)."""
    from omnilab.planning.idwa import omni_velocity

    ax = _ax(ax, 4)
    vx, vy = omni_velocity(theta, v)
    draw_robot(ax, 0.05)
    ax.annotate("", xy=(vx, vy), xytext=(0, 0), arrowprops={"arrowstyle": "-|>", "color": "tab:orange", "lw": 2})
    ax.plot([0, vx], [0, 0], color="tab:blue", lw=3, label=f"vx = |v| cos(theta) = {vx:.3f} m/s")
    ax.plot([vx, vx], [0, vy], color="tab:green", lw=3, label=f"vy = |v| sin(theta) = {vy:.3f} m/s")
    lim = 1.2 * max(abs(v), 1e-3)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.axhline(0, color="0.8", lw=0.5)
    ax.axvline(0, color="0.8", lw=0.5)
    ax.set_title(f"Eq. 9: theta = {np.degrees(theta):.0f} deg, |v| = {v:.2f} m/s")
    ax.legend(loc="lower left", fontsize=8)
    return ax


def plot_free_areas(scan: Scan, debug: IDWADebug, window: str = "I", ax: Any = None, extent: float = 3.0) -> Any:
    """Figs. 17-18: one window's free areas (green chosen, yellow wide enough, grey refused)
    with their chord widths, over the scan."""
    ax = _ax(ax)
    draw_scan(ax, scan, extent)
    draw_robot(ax)
    w = debug.window1 if window == "I" else debug.window2
    draw_window(ax, w, scan.resolution, WINDOW_COLOURS[0 if window == "I" else 1])
    ax.set_title(f"Free areas of window {w.name}: {len(w.areas)} areas, chosen {w.chosen}")
    ax.legend(loc="lower left", fontsize=7)
    return ax


def plot_deflection(debug: IDWADebug, r: float, ax: Any = None) -> Any:
    """Fig. 19 / Eq. 14: the target direction theta_V, the binding obstacle line X at D_R and
    the deflected heading theta_Vnew."""
    ax = _ax(ax, 4.5)
    draw_robot(ax)
    L = 1.5 * (debug.D_R if np.isfinite(debug.D_R) else 1.0)
    for angle, colour, name in ((debug.theta_V, THETA_V, "theta_V"), (debug.theta_Vnew, THETA_VNEW, "theta_Vnew")):
        u = L * _unit(angle)
        ax.annotate("", xy=(u[0], u[1]), xytext=(0, 0), arrowprops={"arrowstyle": "-|>", "color": _rgb(colour), "lw": 2})
        ax.plot([], [], color=_rgb(colour), lw=2, label=f"{name} = {np.degrees(angle):.1f} deg")
    if np.isfinite(debug.theta_min):
        x = debug.D_R * _unit(debug.theta_min)
        ax.plot([0, x[0]], [0, x[1]], "k:", lw=1)
        ax.scatter([x[0]], [x[1]], color="k", zorder=3,
                   label=f"X = {np.degrees(debug.theta_min):.1f} deg, D_R = {debug.D_R:.2f} m")
        circle = np.linspace(0, 2 * np.pi, 60)
        ax.plot(x[0] + r * np.cos(circle), x[1] + r * np.sin(circle), color="0.5", lw=0.8, label=f"r = {r:.2f} m")
    ax.set_xlim(-0.5, L + 0.2)
    ax.set_ylim(-(L + 0.2) / 2, (L + 0.2) / 2)
    case = "deflected: r > D_R tan(theta_R)" if debug.deflected else "clear: r <= D_R tan(theta_R)"
    ax.set_title(f"Eq. 14, {case}", fontsize=9)
    ax.legend(loc="lower left", fontsize=7)
    return ax


def plot_windows(scan: Scan, debug: IDWADebug, ax: Any = None, extent: float = 3.0) -> Any:
    """Figs. 20-21: both dynamic windows, their free areas and the headings they produce."""
    ax = _ax(ax, 6)
    draw_scan(ax, scan, extent)
    draw_robot(ax)
    draw_window(ax, debug.window1, scan.resolution, WINDOW_COLOURS[0], label_widths=False)
    draw_window(ax, debug.window2, scan.resolution, WINDOW_COLOURS[1], label_widths=False)
    draw_headings(ax, debug)
    widened = " (widened)" if debug.window1.widened else ""
    ax.set_title(f"Window I{widened} then window II; speed {debug.speed:.2f} m/s")
    ax.legend(loc="lower left", fontsize=7)
    return ax


def plot_protection(scan: Scan, debug: ProtectedDebug, force_scale: float = 4.0, ax: Any = None,
                    extent: float = 1.5) -> Any:
    """Eqs. 6-8: IDWA's v_new, each repulsion within d_s, and the protected velocity."""
    ax = _ax(ax, 5)
    draw_scan(ax, scan, extent)
    draw_robot(ax)
    apf = debug.apf
    rep = apf.repulsors
    for vec, colour, name in ((debug.v_new, "tab:orange", "alpha v_new (attraction)"),
                              (apf.force, "k", "F = F_att + F_rep (protected)")):
        u = force_scale * vec
        ax.annotate("", xy=(u[0], u[1]), xytext=(0, 0), arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 2})
        ax.plot([], [], color=colour, lw=2, label=name)
    for direction, dist, f in zip(rep.directions, rep.distances, apf.forces):
        p0 = dist * direction
        ax.annotate("", xy=(p0[0] + force_scale * f[0], p0[1] + force_scale * f[1]), xytext=(p0[0], p0[1]),
                    arrowprops={"arrowstyle": "-|>", "color": "tab:red", "lw": 1.5})
    ax.plot([], [], color="tab:red", lw=1.5, label="F_rep (Eq. 7), at each repulsor")
    ax.set_title("APF protection of IDWA's velocity")
    ax.legend(loc="lower left", fontsize=7)
    return ax


def plot_on_image(image_bgr: NDArray[np.uint8], cal: Any, debug: IDWADebug, ax: Any = None) -> Any:
    """The two windows and the final heading drawn over the camera image (floor -> pixel)."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4.6))
    ax.imshow(image_bgr[..., ::-1])
    for k, w in enumerate((debug.window1, debug.window2)):
        px = cal.floor_to_pixel(sector_outline(w.center, w.half_sector, w.distance)[1:-1])
        ax.plot(px[:, 0], px[:, 1], color=_rgb(WINDOW_COLOURS[k]), lw=1.5, label=f"window {w.name}")
        for i, a in enumerate(w.areas):
            apx = cal.floor_to_pixel(area_arc(a, w.distance, 2 * np.pi / debug.effective_ranges.shape[0], window=w))
            ax.plot(apx[:, 0], apx[:, 1], color=_rgb(area_colour(w, i)), lw=4, alpha=0.8)
    ray = np.outer(np.linspace(0.3, 1.5, 10), _unit(debug.theta_Vnew))
    h = cal.floor_to_pixel(ray)
    ax.plot(h[:, 0], h[:, 1], color=_rgb(THETA_VNEW), lw=2, label="theta_Vnew")
    ax.set_axis_off()
    ax.legend(loc="lower right", fontsize=7)
    return ax


def format_areas(window: WindowResult) -> str:
    """A text table of one window's free areas: lines, angles, width, cost, verdict."""
    rows = [f"window {window.name}: distance {window.distance:.2f} m, sector "
            f"{np.degrees(window.center):+.1f} +- {np.degrees(window.half_sector):.0f} deg"
            + (" (widened)" if window.widened else ""),
            " #  lines   from    to  width(m)  cost(deg)  verdict"]
    for i, a in enumerate(window.areas):
        verdict = "CHOSEN" if i == window.chosen else ("wide enough" if a.wide_enough else "too narrow")
        width = f"{a.width:8.3f}" if np.isfinite(a.width) else "    open"
        rows.append(f"{i:2d} {a.n_lines:5d} {np.degrees(a.first_angle):+6.0f} {np.degrees(a.last_angle):+5.0f} "
                    f"{width}  {np.degrees(a.cost):9.1f}  {verdict}")
    return "\n".join(rows)


def plot_spa_step(scan: Scan, goal_robot: Array, params: Any, limits: Any = None) -> Any:
    """One SPA step with ``params`` (SPAParams) on ``scan``, drawn as windows + protection
    (what the notebook's sliders call)."""
    import matplotlib.pyplot as plt

    from omnilab.planning.spa import SPA

    spa = SPA(params, limits)
    res = spa.step(scan, np.asarray(goal_robot, dtype=float), np.zeros(3), 0.05)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 5))
    plot_windows(scan, res.debug.inner, ax=a1)
    plot_protection(scan, res.debug, ax=a2)
    fig.tight_layout()
    return fig
