"""One tick's pipeline decision as plain data: what a recording stores and what a diff compares.

:func:`decision_record` reads the debug records the planners return (nothing is recomputed):

- ``command``: (vx m/s, vy m/s, omega rad/s), what the pipeline handed the sink;
- ``heading``: rad, robot frame, the direction the command sends the robot (None for a stop):
  what the diff's "largest heading change" measures, whatever the method;
- ``headings``: every heading the method computed on the way (target ``theta_V``, window I's,
  window II's, IDWA's ``theta_Vnew``, the protected velocity's, the command's);
- ``areas``: for the IDWA, the free area chosen in each dynamic window (first line index,
  number of lines, first/last angle rad, width m: Eq. 11's chord) or None when none was chosen;
- ``limits_met``: which limits shaped the command this tick (``"max_speed"``, ``"max_omega"``,
  ``"accel_window"``) and ``fallback``: the IDWA's fallback, "frame unusable", "no frame yet";
- ``stop``: why this tick did not drive, by kind ("no frame yet", "dark", "washed out", "uniform",
  "frozen", "stale", "unusable", or the source's hold: "e-stop", "controller silent", ...; "" when
  it drove on a healthy frame), ``problem`` the full reason, ``frame_age`` s the age of the frame
  the tick used (its time minus the frame's capture time);
- ``nearest``: m, the nearest obstacle on the scan (``null`` when nothing is seen).

Every float is kept exactly (the JSON round trip of :mod:`omnilab.recording.schema` is exact),
so decisions of a replay compare bit for bit with the recorded ones.
"""

from __future__ import annotations

import math
from typing import Any

from omnilab.recording.schema import num, nums

COMPARED = ("command", "heading", "headings", "areas")  # what "the same decision" means


def _area(window: Any) -> dict[str, Any] | None:
    if window is None or window.chosen < 0:
        return None
    a = window.areas[window.chosen]
    return {"start": int(a.start), "n_lines": int(a.n_lines), "first_angle": num(a.first_angle),
            "last_angle": num(a.last_angle), "width": num(a.width), "heading": num(a.heading)}


def _direction(v: Any) -> float | None:
    vx, vy = float(v[0]), float(v[1])
    return math.atan2(vy, vx) if (vx or vy) else None


def decision_record(tick_index: int, frame_index: int | None, command: Any, result: Any,
                    limits: Any = None, dt: float | None = None,
                    velocity: Any = None) -> dict[str, Any]:
    """The decision of one tick as a JSON-ready dict (see the module docstring).

    ``command``: the Command handed to the sink; ``result``: the PipelineResult (None before the
    first usable frame); ``limits``: the planner's VelocityLimits (to say which ones were met);
    ``dt`` s and ``velocity`` (3,) the tick's period and velocity (for the acceleration window).
    """
    cmd = [float(command.vx), float(command.vy), float(command.omega)]
    out: dict[str, Any] = {"tick": int(tick_index), "frame": frame_index, "command": cmd,
                           "method": "", "heading": _direction(cmd), "headings": {}, "areas": {},
                           "limits_met": [], "fallback": "", "ok": True, "nearest": None}
    if result is None:
        out["fallback"] = out["stop"] = "no frame yet"
        return out
    out["nearest"] = num(result.scan.nearest()[0])
    out["timings"] = {k: float(v) for k, v in result.timings}
    problem = str(getattr(result, "problem", ""))
    if problem:
        out["ok"] = False
        out["fallback"] = "frame unusable"
    out["stop"] = str(getattr(result, "stop", "")) or ("unusable" if problem else "")
    out["problem"] = problem
    out["frame_age"] = num(getattr(result, "age", math.nan))
    debug = result.plan.debug
    inner = getattr(debug, "inner", None)
    idwa = inner if hasattr(inner, "theta_Vnew") else (debug if hasattr(debug, "theta_Vnew") else None)
    headings: dict[str, float | None] = {}
    if idwa is not None:
        headings.update(target=num(idwa.theta_V), window1=num(idwa.window1.heading),
                        window2=num(idwa.window2.heading), theta_Vnew=num(idwa.theta_Vnew))
        out["areas"] = {"I": _area(idwa.window1), "II": _area(idwa.window2)}
        out["fallback"] = out["fallback"] or idwa.fallback
        out["method"] = "idwa"
    if hasattr(debug, "v_protected"):
        headings["protected"] = _direction(debug.v_protected)
        headings["proposed"] = _direction(debug.v_new)
        out["method"] = "spa" if idwa is not None else "dwa_apf"
        out["local_minimum"] = bool(debug.apf.local_minimum)
    elif hasattr(debug, "local_minimum"):  # the APF alone
        headings["protected"] = _direction(debug.velocity)
        out["method"] = "apf"
        out["local_minimum"] = bool(debug.local_minimum)
    elif hasattr(debug, "braking"):  # the DWA alone
        out["method"] = "dwa"
        out["dwa_chosen"] = int(debug.chosen)
        if debug.braking:
            out["fallback"] = out["fallback"] or f"braking: {debug.reason}"
    elif isinstance(debug, str):
        out["fallback"] = out["fallback"] or debug
    headings["command"] = _direction(cmd)
    out["headings"] = headings
    out["limits_met"] = limits_met(cmd, debug, limits, dt, velocity)
    return out


def limits_met(cmd: list[float], debug: Any, limits: Any, dt: float | None, velocity: Any) -> list[str]:
    """Which limits the command sits on: its speed at ``max_speed``, its yaw rate at
    ``max_omega``, its change at ``max_accel * dt`` (to 1e-9 relative) from the velocity the
    window started from: ``debug.window_from`` where the plan names it (the APF-protected methods;
    SPA's ``window_origin: commanded`` starts from the last command), else ``velocity``."""
    if limits is None:
        return []
    velocity = getattr(debug, "window_from", velocity)
    out = []
    speed = math.hypot(cmd[0], cmd[1])
    if speed > 0 and abs(speed - limits.max_speed) <= 1e-9 * limits.max_speed:
        out.append("max_speed")
    if cmd[2] and abs(abs(cmd[2]) - limits.max_omega) <= 1e-9 * limits.max_omega:
        out.append("max_omega")
    if dt is not None and velocity is not None:
        vx, vy = float(velocity[0]), float(velocity[1])
        lim = limits.max_accel * dt
        if lim > 0 and abs(math.hypot(cmd[0] - vx, cmd[1] - vy) - lim) <= 1e-9 * max(lim, 1e-12):
            out.append("accel_window")
    return out


def same_decision(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Bit-for-bit equality of what :data:`COMPARED` names."""
    return all(a.get(k) == b.get(k) for k in COMPARED)


def scan_lists(scan: Any) -> dict[str, Any]:
    """A Scan as JSON-ready lists (inf as None)."""
    return {"angles": nums(scan.angles), "ranges": nums(scan.ranges), "boundary": nums(scan.boundary),
            "max_range": float(scan.max_range), "scan_time": float(scan.time)}


def describe(d: dict[str, Any]) -> str:
    """A decision record in a few readable lines (degrees and m/s at this edge)."""
    def deg(x: float | None) -> str:
        return "-" if x is None else f"{math.degrees(x):+.1f} deg"

    vx, vy, om = d["command"]
    lines = [f"tick {d['tick']}, frame {d.get('frame')}: command vx {vx:+.3f} vy {vy:+.3f} m/s, "
             f"omega {om:+.3f} rad/s (speed {math.hypot(vx, vy):.3f} m/s, heading {deg(d.get('heading'))})"]
    h = d.get("headings") or {}
    if h:
        lines.append("headings: " + ", ".join(f"{k} {deg(v)}" for k, v in h.items()))
    for w, a in (d.get("areas") or {}).items():
        if a is None:
            lines.append(f"window {w}: no free area chosen")
        else:
            width = "unbounded" if a["width"] is None else f"{a['width']:.2f} m wide"
            lines.append(f"window {w}: area of {a['n_lines']} lines from {deg(a['first_angle'])} to "
                         f"{deg(a['last_angle'])}, {width}, heading {deg(a['heading'])}")
    nearest = d.get("nearest")
    lines.append(f"nearest obstacle: {'none seen' if nearest is None else f'{nearest:.3f} m'}; limits met: "
                 f"{', '.join(d.get('limits_met') or []) or 'none'}; fallback: {d.get('fallback') or 'none'}")
    return "\n".join(lines)
