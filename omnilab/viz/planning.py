"""Rerun logging of the planners' debug records (DWA and APF; others through what they contain).

Entity paths (``root`` defaults to ``robot``, robot frame, m; plots under ``plots``):

- ``robot/dwa/candidates``  candidate trajectories coloured by the smoothed objective G (dark blue
  low .. yellow high), inadmissible ones dim red; ``robot/dwa/chosen`` the chosen one;
  ``robot/dwa/points`` the obstacle points within reach.
- ``robot/apf/attraction``, ``robot/apf/repulsion`` (one arrow per repulsor, drawn at the
  obstacle), ``robot/apf/force`` (the resultant), ``robot/apf/safe_distance`` (circle d_s).
- ``plots/dwa/...``: heading, dist, velocity of the chosen sample, share of admissible samples,
  braking; ``plots/apf/...``: |F|, clearance, local minimum, oscillating, flips.

Forces are in m/s and drawn ``force_scale`` m per m/s. Put the logs on the timeline with
:func:`omnilab.viz.set_frame` first.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from omnilab.planning.apf import ApfDebug
from omnilab.planning.base import PlanResult
from omnilab.planning.dwa import DWADebug
from omnilab.viz import FIELD, PLOTS, ROBOT

MAX_CANDIDATES = 60  # trajectories drawn per step at most (evenly thinned)
MAX_POINTS = 11  # poses per drawn trajectory at most (the recording stays small at 20 Hz)


def score_colours(score: NDArray[np.float64], valid: NDArray[np.bool_]) -> NDArray[np.uint8]:
    """(S, 3) RGB: dark blue (low) -> green -> yellow (high) over the valid scores; dim red elsewhere."""
    out = np.tile(np.array([110, 30, 30], dtype=np.uint8), (score.shape[0], 1))
    if valid.any():
        s = score[valid]
        t = (s - s.min()) / max(float(s.max() - s.min()), 1e-12)
        low, mid, high = np.array([40, 30, 120.0]), np.array([30, 170, 110.0]), np.array([250, 230, 40.0])
        rgb = np.where(t[:, None] < 0.5, low + (mid - low) * (2 * t[:, None]),
                       mid + (high - mid) * (2 * t[:, None] - 1))
        out[valid] = rgb.astype(np.uint8)
    return out


def _plots_root(root: str) -> str:
    return PLOTS + root[len(ROBOT):] if root.startswith(ROBOT) else f"{root}/plots"


def log_dwa(rec: rr.RecordingStream, debug: DWADebug, root: str = ROBOT, plots: str | None = None,
            max_candidates: int = MAX_CANDIDATES) -> None:
    """One DWA step: candidates coloured by score, the chosen trajectory, points and scalars."""
    plots = plots or _plots_root(root)
    traj = debug.trajectories
    s = traj.shape[0]
    keep = np.unique(np.linspace(0, s - 1, min(s, max_candidates)).round().astype(int))
    if debug.chosen >= 0 and debug.chosen not in keep:
        keep = np.append(keep, debug.chosen)
    steps = np.unique(np.linspace(0, traj.shape[1] - 1, min(traj.shape[1], MAX_POINTS - 1)).round().astype(int))
    valid = debug.reachable
    colours = score_colours(np.nan_to_num(debug.smoothed), valid)
    strips = [np.vstack([[0.0, 0.0], traj[i, steps, :2]]) for i in keep]
    rec.log(f"{root}/dwa/candidates", rr.LineStrips2D(strips, colors=colours[keep], radii=0.004))
    if debug.chosen >= 0:
        best = np.vstack([[0.0, 0.0], traj[debug.chosen, :, :2]])
        rec.log(f"{root}/dwa/chosen", rr.LineStrips2D([best], colors=[[255, 255, 255]], radii=0.012))
    else:
        rec.log(f"{root}/dwa/chosen", rr.Clear(recursive=False))
    rec.log(f"{root}/dwa/points", rr.Points2D(debug.points, radii=0.02, colors=[[255, 120, 0]]))
    if debug.chosen >= 0:
        t = debug.terms
        i = debug.chosen
        rec.log(f"{plots}/dwa/heading_deg", rr.Scalars(float(t.heading[i])))
        rec.log(f"{plots}/dwa/dist", rr.Scalars(float(t.clearance[i])))
        rec.log(f"{plots}/dwa/velocity", rr.Scalars(float(t.velocity[i])))
        rec.log(f"{plots}/dwa/score", rr.Scalars(float(debug.smoothed[i])))
    rec.log(f"{plots}/dwa/admissible_share", rr.Scalars(float(valid.mean())))
    rec.log(f"{plots}/dwa/braking", rr.Scalars(float(debug.braking)))


def log_apf(rec: rr.RecordingStream, debug: ApfDebug, root: str = ROBOT, plots: str | None = None,
            safe_distance: float | None = None, force_scale: float = 2.0) -> None:
    """One APF evaluation: attraction, each repulsion, the resultant, d_s, and scalars."""
    plots = plots or _plots_root(root)
    o = [[0.0, 0.0]]
    rec.log(f"{root}/apf/attraction", rr.Arrows2D(origins=o, vectors=[debug.attraction * force_scale],
                                                 colors=[[60, 200, 60]], radii=0.008))
    rep = debug.repulsors
    at = rep.directions * rep.distances[:, None] if rep.distances.size else np.zeros((0, 2))
    rec.log(f"{root}/apf/repulsion", rr.Arrows2D(origins=at, vectors=debug.forces * force_scale,
                                                colors=[[230, 60, 60]], radii=0.006))
    rec.log(f"{root}/apf/force", rr.Arrows2D(origins=o, vectors=[debug.force * force_scale],
                                            colors=[[255, 255, 255]], radii=0.012))
    if safe_distance is not None:
        a = np.linspace(0, 2 * np.pi, 73)
        ring = safe_distance * np.stack([np.cos(a), np.sin(a)], axis=-1)
        rec.log(f"{root}/apf/safe_distance", rr.LineStrips2D([ring], colors=[[230, 60, 60]], radii=0.003),
                static=True)
    rec.log(f"{plots}/apf/force", rr.Scalars(float(np.hypot(*debug.force))))
    clearance = debug.clearance
    if np.isfinite(clearance):
        rec.log(f"{plots}/apf/clearance", rr.Scalars(clearance))
    rec.log(f"{plots}/apf/local_minimum", rr.Scalars(float(debug.local_minimum)))
    rec.log(f"{plots}/apf/oscillating", rr.Scalars(float(debug.oscillating)))
    rec.log(f"{plots}/apf/flips", rr.Scalars(float(debug.flips)))


def _nested(debug: Any) -> list[Any]:
    """DWADebug / ApfDebug records inside another planner's debug record (one level deep)."""
    if isinstance(debug, DWADebug | ApfDebug):
        return [debug]
    if dataclasses.is_dataclass(debug) and not isinstance(debug, type):
        return [getattr(debug, f.name) for f in dataclasses.fields(debug)
                if isinstance(getattr(debug, f.name), DWADebug | ApfDebug)]
    return []


def log_plan_result(rec: rr.RecordingStream, result: PlanResult, root: str = ROBOT) -> None:
    """Whatever planning debug this viz knows in ``result`` (DWA, APF, or nested in SPA's record),
    plus the command under ``plots/command``."""
    plots = _plots_root(root)
    for debug in _nested(result.debug):
        if isinstance(debug, DWADebug):
            log_dwa(rec, debug, root, plots)
        else:
            log_apf(rec, debug, root, plots)
    c = result.command
    rec.log(f"{plots}/command/vx", rr.Scalars(c.vx))
    rec.log(f"{plots}/command/vy", rr.Scalars(c.vy))
    rec.log(f"{plots}/command/omega", rr.Scalars(c.omega))


def planning_blueprint(suffixes: tuple[str, ...] = ("",), names: tuple[str, ...] | None = None) -> rrb.Blueprint:
    """For each run (entity roots ``field<suffix>``, ``robot<suffix>``, ``plots<suffix>``): the field
    from above beside the robot frame (trajectories, forces), and the run's plots underneath."""
    names = names or tuple(s.strip("_") or "run" for s in suffixes)
    rows = [rrb.Horizontal(rrb.Spatial2DView(name=f"{n}: field", origin=f"{FIELD}{s}"),
                           rrb.Spatial2DView(name=f"{n}: robot frame", origin=f"{ROBOT}{s}"),
                           rrb.TimeSeriesView(name=f"{n}: plots", origin=f"{PLOTS}{s}"),
                           column_shares=[3, 2, 2])
            for s, n in zip(suffixes, names)]
    return rrb.Blueprint(rrb.Vertical(*rows), collapse_panels=True)
