"""One Rerun viewer layout per notebook: image space (pixels) and metric space (metres) never share
a view, and each view shows what its cell teaches.

Spaces: ``camera/...`` is the omni image (px); ``field/...`` the world frame seen from above (m);
``robot/...`` the robot frame (m, x forward); ``plots/...`` scalars on the timelines. A view has
one space as its origin, so a 659 x 493 px image never squeezes a 6 m field into its corner.
Time series are grouped by unit (degrees, metres, m/s, flags), a few to a notebook, never one view
per scalar. Robot-frame views open on the robot's surroundings (``ROBOT_BOUNDS``).
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb
import rerun.blueprint.archetypes as rrba
import rerun.blueprint.encodings as rrbe

from omnilab.viz import CAMERA, FIELD, PLOTS, ROBOT

ROBOT_BOUNDS = ((-1.5, 3.0), (-2.0, 2.0))  # m, (x range, y range) a robot-frame view opens on
FIELD_BOUNDS = ((-3.1, 3.1), (-2.1, 2.1))  # m, the 6 m x 4 m carpet


def _bounds(b: tuple[tuple[float, float], tuple[float, float]]) -> rrb.VisualBounds2D:
    return rrb.VisualBounds2D(x_range=list(b[0]), y_range=list(b[1]))


def field(name: str = "Field (world frame, m)", origin: str = FIELD) -> rrb.Spatial2DView:
    return rrb.Spatial2DView(name=name, origin=origin, visual_bounds=_bounds(FIELD_BOUNDS))


def robot(name: str = "Robot frame (m, x forward)", origin: str = ROBOT, contents: Sequence[str] | None = None
          ) -> rrb.Spatial2DView:
    kw = {"contents": list(contents)} if contents else {}
    return rrb.Spatial2DView(name=name, origin=origin, visual_bounds=_bounds(ROBOT_BOUNDS), **kw)


def camera(name: str = "Camera (image, px)", origin: str = CAMERA) -> rrb.Spatial2DView:
    return rrb.Spatial2DView(name=name, origin=origin)


def series(name: str, paths: Sequence[str]) -> rrb.TimeSeriesView:
    """One time-series view of a few scalars of one unit (entity paths, ``$origin``-free)."""
    return rrb.TimeSeriesView(name=name, origin="/", contents=list(paths))


def _blueprint(*parts: rrb.Container | rrb.View, shares: Sequence[float]) -> rrb.Blueprint:
    return rrb.Blueprint(rrb.Vertical(*parts, row_shares=list(shares)), collapse_panels=True)


def calibration_01() -> rrb.Blueprint:
    """Notebook 01: the camera image with detections, predicted markers, annulus and residuals
    (px); beside it the markers on the floor (m) and the held-out error table."""
    return rrb.Blueprint(
        rrb.Horizontal(
            camera("Camera: detected (circles) and predicted (crosses) markers (px)"),
            rrb.Vertical(rrb.Spatial2DView(name="Markers on the floor (robot frame, m)", origin=f"{ROBOT}/calibration"),
                         rrb.TextDocumentView(name="Held-out error per distance band",
                                              origin=f"{ROBOT}/calibration/error_table"),
                         row_shares=[3, 2]),
            column_shares=[3, 2]),
        collapse_panels=True)


def vision_02() -> rrb.Blueprint:
    """Notebook 02: the image with the masks and scan lines (px) beside the scan in the robot
    frame (m); each stage's time (ms) underneath."""
    return _blueprint(
        rrb.Horizontal(camera("Camera: masks and scan lines (px)"),
                       robot("Scan points (robot frame, m)"), column_shares=[3, 2]),
        series("Time per stage (ms)", [f"{PLOTS}/timing/**"]),
        shares=[3, 2])  # the plot taller than its legend of six stages


def dwa_03() -> rrb.Blueprint:
    """Notebook 03: the robot on the field (m) beside the DWA's candidate arcs coloured by score
    and the chosen one (robot frame, m); the chosen arc's speed and the admissible share below."""
    return _blueprint(
        rrb.Horizontal(field(), robot("Candidate arcs by score, chosen arc white (robot frame, m)"),
                       column_shares=[1, 1]),
        rrb.Horizontal(series("Speed (m/s) and nearest obstacle (m)",
                              [f"{PLOTS}/speed", f"{PLOTS}/nearest_obstacle"]),
                       series("Admissible share of the window, braking (0..1)",
                              [f"{PLOTS}/dwa/admissible_share", f"{PLOTS}/dwa/braking"])),
        shares=[3, 1])


def apf_04(suffixes: Sequence[str] = ("_minimum", "_oscillation")) -> rrb.Blueprint:
    """Notebook 04: per run a row: the field (m), the forces in the robot frame (attraction green,
    repulsions red at their obstacles, resultant white; m), and |F| with the failure flags."""
    rows = []
    for s in suffixes:
        n = s.strip("_")
        rows.append(rrb.Horizontal(
            field(f"{n}: field (m)", f"{FIELD}{s}"),
            robot(f"{n}: forces (robot frame, m)", f"{ROBOT}{s}"),
            series(f"{n}: |F| (m/s), local minimum, oscillating (0/1)",
                   [f"{PLOTS}{s}/apf/force", f"{PLOTS}{s}/apf/local_minimum", f"{PLOTS}{s}/apf/oscillating"]),
            column_shares=[3, 2, 2]))
    return _blueprint(*rows, shares=[1] * len(rows))


def spa_05() -> rrb.Blueprint:
    """Notebook 05: what section 3 builds, each in its own space. Top: the two dynamic windows,
    their free areas (green chosen, yellow wide enough, grey refused; chord widths as labels),
    the headings and the APF forces in the robot frame (m), beside the robot on the field (m) and
    the first camera frame with both windows projected onto it (px). Bottom: headings (deg),
    distances (m), speed (m/s)."""
    return _blueprint(
        rrb.Horizontal(
            robot("Windows I/II, free areas, headings, forces (robot frame, m)"),
            rrb.Vertical(field(), camera("First camera frame with both windows (px)"), row_shares=[1, 1]),
            column_shares=[3, 2]),
        rrb.Horizontal(
            series("Headings (deg)",
                   [f"{PLOTS}/idwa/theta_V", f"{PLOTS}/idwa/theta_Vnew", f"{PLOTS}/spa/apf_turn_deg"]),
            series("Distances (m)", [f"{PLOTS}/idwa/D_R", f"{PLOTS}/idwa/width_chosen", f"{PLOTS}/apf/clearance"]),
            series("Speed (m/s), |F|", [f"{PLOTS}/idwa/speed", f"{PLOTS}/apf/force"])),
        shares=[3, 1])


def challenge_06(methods: Sequence[str]) -> rrb.Blueprint:
    """Notebook 06: the methods' fields side by side on one timeline (m), and their speeds."""
    views = [field(f"{m} (field, m)", f"{FIELD}_{m}") for m in methods]
    return _blueprint(
        rrb.Grid(*views, grid_columns=2),  # 2 x 2 for four (left to itself, a wide cell got a row of four)
        series("Speed of each method (m/s)", [f"{PLOTS}_{m}/speed" for m in methods]),
        shares=[5, 2])  # the plot tall enough for a legend of four


def hil_08() -> rrb.Blueprint:
    """Notebook 08: the robot on the field by odometry and its true path (m) beside the scan with
    the robot and the command (robot frame, m), each half the width (a third of it left the scan
    a few pixels); below the camera frame (px) and the commanded speeds over the wheel speeds the
    encoders report; at the bottom the base's status lines across the whole width (a status line
    is some 150 characters; the entity path, the same on every line, is not shown)."""
    status = rrb.TextLogView(name="Base status", origin="base", columns=rrba.TextLogColumns(text_log_columns=[
        rrbe.TextLogColumn("EntityPath", visible=False), rrbe.TextLogColumn("LogLevel"), rrbe.TextLogColumn("Body")]))
    return _blueprint(
        rrb.Horizontal(field("Field: odometry and true path (world frame, m)"),
                       robot("Scan, robot and command (robot frame, m)"), column_shares=[1, 1]),
        rrb.Horizontal(camera(),
                       rrb.Vertical(series("Command: speed (m/s), omega (rad/s)", [f"{PLOTS}/speed", f"{PLOTS}/omega"]),
                                    series("Wheel speeds (rad/s)", [f"{PLOTS}/wheel_speeds"])),
                       column_shares=[2, 3]),
        status,
        shares=[3, 2, 1.4])  # the status row: its header and four lines
