"""The two dynamic windows (Figs. 20-21): the choice with its hysteresis, window I, its
widening, window II and the fallback.

Window I looks far (``far_distance``, 2.5 m) over +-``far_half_sector`` (60 degrees) around the
target direction and chooses the area whose heading deviates least from the target (Fig. 17's
priority: "the area closer to the target point takes precedence"); if no area there is wide
enough it widens to +-``far_wide_half_sector`` (120 degrees). Window II looks near
(``near_distance``, 0.85 m) over +-``near_half_sector`` (75 degrees) around window I's heading,
takes that heading as its target and chooses the final area and heading. Both windows keep
hysteresis: the area holding the previous frame's heading is kept unless another one beats it
by more than ``hysteresis`` (rad). The team's choice rule (``choice_rule="team"``): the widest
area (most lines), with the same hysteresis.

Ours: when window II finds no wide enough area, the widest free area of the whole circle is
taken (the fallback, "no area in window II").

:func:`plan_windows` runs this readable form (``IDWAParams.backend = "numpy"``, the default) or
its compiled twin (``"numba"``, :func:`omnilab.planning.kernels.plan_windows_twin`), which makes
the same decisions; both give the same records.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from omnilab.planning.base import make_record
from omnilab.planning.idwa.areas import TWO_PI, classify, free_areas, window_geometry
from omnilab.planning.idwa.params import IDWAParams
from omnilab.planning.idwa.records import FreeArea, WindowResult

Array = NDArray[np.float64]
Previous = tuple[float | None, float | None]  # the headings (rad) windows I and II chose last
NO_AREA_II = "no area in window II"


class WindowsDecision(NamedTuple):
    """Both windows of one step: their records and the final heading."""

    window1: WindowResult
    window2: WindowResult
    heading: float  # rad, theta_Vnew
    fallback: str  # "" or NO_AREA_II
    ahead: float  # m, the nearest range within +-ahead_half_angle of the heading (inf: none)
    heading_line: int  # index of the scan line nearest the heading
    narrow_found: bool  # window I's own sector (not widened) had a wide enough area


def holds(area: FreeArea, angle: float, res: float) -> bool:
    """Does ``angle`` (rad) lie within the area's free lines (half a line either side)?"""
    return (angle - area.first_angle + 0.5 * res) % TWO_PI <= area.n_lines * res


def choose_area(areas: list[FreeArea], previous: float | None, hysteresis: float, choice_rule: str,
                res: float) -> int:
    """Index of the chosen area among the wide-enough ones (-1 when there is none).

    Paper (Fig. 17): least cost (deviation from the target); team: most lines (widest). In
    both, the area holding the ``previous`` heading (rad) is kept unless another beats it by
    more than ``hysteresis`` (rad; the team's 4 lines)."""
    ok = [i for i, a in enumerate(areas) if a.wide_enough]
    if not ok:
        return -1
    score = {i: (areas[i].cost if choice_rule == "paper" else -areas[i].n_lines * res) for i in ok}
    best = min(ok, key=score.__getitem__)
    if previous is not None:
        for i in ok:
            if holds(areas[i], previous, res) and score[i] <= score[best] + hysteresis:
                return i
    return best


def ahead_nearest(angles: Array, d: Array, heading: float, half_angle: float) -> tuple[float, int]:
    """The nearest range (m) among the lines within ``half_angle`` (rad) of ``heading`` (inf when
    none) and the index of the line nearest in angle to the heading."""
    gap = np.abs((angles - heading + math.pi) % TWO_PI - math.pi)
    inside = gap <= half_angle
    return (float(d[inside].min()) if inside.any() else math.inf), int(np.argmin(gap))


def plan_windows(d: Array, angles: Array, far: float, near: float, theta_v: float, previous: Previous,
                 p: IDWAParams, may_widen: bool = True, keep_wide: bool = False) -> WindowsDecision:
    """Both windows of one step on the effective ranges ``d`` (N,) m of the evenly spaced lines
    ``angles`` (N,) rad: window I at ``far`` m around the target direction ``theta_v`` (rad),
    window II at ``near`` m around window I's heading. ``previous``: the headings both windows
    chose last (None: no hysteresis). Window I widens when its sector has no wide enough area
    and ``may_widen``, or whatever its sector has when ``keep_wide`` (the planner's widening
    hysteresis; the paper: ``may_widen``, not ``keep_wide``). The backend is ``p.backend``."""
    if p.backend == "numba":
        return _records_of_twin(d, angles, far, near, theta_v, previous, p, may_widen, keep_wide)
    angle0, res = float(angles[0]), TWO_PI / d.shape[0]
    r = p.clearance_radius

    def window(distance: float) -> tuple[NDArray[np.bool_], tuple, dict]:
        blocked, runs = classify(d, distance, p.min_free_run, p.min_blocked_run)
        return blocked, runs, window_geometry(d, runs, distance, angle0, res, r, p.deflection, p.chord_lines,
                                                  p.crossed_rule)

    def look(name: str, win: tuple, distance: float, center: float, half: float, prev: float | None,
             widened: bool = False) -> WindowResult:
        blocked, runs, geometry = win
        areas = free_areas(runs, geometry, angle0, res, center, half, center, p.heading_rule, p.required_width)
        chosen = choose_area(areas, prev, p.hysteresis, p.choice_rule, res)
        return make_record(WindowResult, name=name, center=center, half_sector=half, distance=distance,
                           target=center, blocked=blocked, areas=tuple(areas), chosen=chosen,
                           heading=areas[chosen].heading if chosen >= 0 else center, widened=widened)

    win1, win2 = window(far), window(near)
    w1 = look("I", win1, far, theta_v, p.far_half_sector, previous[0])
    narrow_found = w1.chosen >= 0
    if p.far_wide_half_sector > p.far_half_sector and (keep_wide or (not narrow_found and may_widen)):
        w1 = look("I", win1, far, theta_v, p.far_wide_half_sector, previous[0], widened=True)
    w2 = look("II", win2, near, w1.heading, p.near_half_sector, previous[1])
    fallback = ""
    if w2.chosen >= 0:
        heading = w2.heading
    else:  # nothing wide enough near: the widest free area of the whole circle
        fallback = NO_AREA_II
        around = look("II", win2, near, w1.heading, math.pi, None)
        heading = w1.heading
        if around.areas:
            best = max(around.areas, key=lambda a: (a.width if math.isfinite(a.width) else 1e9, -a.cost))
            heading = best.heading
    return WindowsDecision(w1, w2, heading, fallback, *ahead_nearest(angles, d, heading, p.ahead_half_angle),
                           narrow_found)


def _records_of_twin(d: Array, angles: Array, far: float, near: float, theta_v: float, previous: Previous,
                     p: IDWAParams, may_widen: bool, keep_wide: bool) -> WindowsDecision:
    """:func:`plan_windows` by the compiled twin: its typed result turned into the same records."""
    from omnilab.planning.kernels import plan_windows_twin

    t = plan_windows_twin(d, angles, far, near, theta_v, previous, p, may_widen, keep_wide)
    a = t.areas
    rows = zip(a.start.tolist(), a.n_lines.tolist(), a.first_angle.tolist(), a.last_angle.tolist(),
               a.width.tolist(), a.lo.tolist(), a.hi.tolist(), a.heading.tolist(), a.cost.tolist(),
               a.wide_enough.tolist(), a.bind_angle.tolist(), a.bind_distance.tolist(), a.deflected.tolist())
    areas = [make_record(FreeArea, start=st, n_lines=ln, first_angle=fa, last_angle=la, width=wd, chord=ch, lo=lo,
                         hi=hi, heading=hd, cost=co, wide_enough=we, bind_angle=ba, bind_distance=bd, deflected=de)
             for (st, ln, fa, la, wd, lo, hi, hd, co, we, ba, bd, de), ch in zip(rows, a.chord)]
    n1 = t.n_areas1
    w1 = make_record(WindowResult, name="I", center=theta_v, half_sector=t.half_sector1, distance=far,
                     target=theta_v, blocked=t.blocked[0], areas=tuple(areas[:n1]), chosen=t.chosen1,
                     heading=t.heading1, widened=t.widened)
    w2 = make_record(WindowResult, name="II", center=t.heading1, half_sector=p.near_half_sector, distance=near,
                     target=t.heading1, blocked=t.blocked[1], areas=tuple(areas[n1:]), chosen=t.chosen2,
                     heading=t.heading2, widened=False)
    return WindowsDecision(w1, w2, t.heading, NO_AREA_II if t.fell_back else "", t.ahead, t.heading_line,
                           t.narrow_found)
