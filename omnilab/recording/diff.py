"""Compare two decision sets of the same recorded ticks (recorded and replayed, or two replays).

Per tick: the command, the chosen free areas and the headings (:data:`decision.COMPARED`),
bit for bit. :class:`DecisionDiff` says how many ticks were compared, which differ, the first
one that differs, and the largest change of the final heading (rad, wrapped to [0, pi]).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from omnilab.recording.decision import COMPARED


def _wrap(a: float) -> float:
    return abs((a + math.pi) % (2.0 * math.pi) - math.pi)


@dataclass(frozen=True)
class TickDiff:
    tick: int
    frame: int | None
    fields: tuple[str, ...]  # which of COMPARED differ
    heading_change: float  # rad, |replayed - recorded| final heading (nan if either has none)
    command_a: tuple[float, ...]
    command_b: tuple[float, ...]


@dataclass(frozen=True)
class DecisionDiff:
    compared: int  # ticks present in both
    differing: tuple[TickDiff, ...]
    only_a: tuple[int, ...] = ()  # ticks only in the first set
    only_b: tuple[int, ...] = ()
    labels: tuple[str, str] = ("recorded", "replayed")
    ticks: tuple[int, ...] = field(default=())  # the ticks compared, in order

    @property
    def identical(self) -> bool:
        return not self.differing and not self.only_a and not self.only_b

    @property
    def first(self) -> TickDiff | None:
        return self.differing[0] if self.differing else None

    @property
    def differing_ticks(self) -> list[int]:
        return [d.tick for d in self.differing]

    @property
    def max_heading_change(self) -> tuple[float, int | None]:
        """(largest heading change rad, its tick); (0, None) when nothing changed."""
        best, at = 0.0, None
        for d in self.differing:
            if not math.isnan(d.heading_change) and d.heading_change > best:
                best, at = d.heading_change, d.tick
        return best, at

    def report(self) -> str:
        """The lines ``omnilab replay --diff`` prints (``name: value unit``)."""
        a, b = self.labels
        lines = [f"ticks_compared: {self.compared}", f"ticks_differing: {len(self.differing)}"]
        if self.only_a or self.only_b:
            lines.append(f"ticks_only_{a}: {len(self.only_a)}")
            lines.append(f"ticks_only_{b}: {len(self.only_b)}")
        if self.first is None:
            lines.append(f"first_difference: none ({b} decisions are bit-for-bit the {a} ones)")
        else:
            f = self.first
            lines.append(f"first_difference: tick {f.tick} (frame {f.frame}; {', '.join(f.fields)})")
            for name, (vx, vy, omega) in ((a, f.command_a), (b, f.command_b)):
                lines.append(f"first_command_{name}: vx {vx:+.4f} m/s, vy {vy:+.4f} m/s, omega {omega:+.4f} rad/s")
            h, t = self.max_heading_change
            lines.append(f"max_heading_change: {math.degrees(h):.2f} deg (tick {t})")
        return "\n".join(lines)


def heading_change(a: dict[str, Any], b: dict[str, Any]) -> float:
    ha, hb = a.get("heading"), b.get("heading")
    if ha is None or hb is None:
        return math.nan
    return _wrap(float(hb) - float(ha))


def diff_decisions(a: dict[int, dict[str, Any]], b: dict[int, dict[str, Any]],
                   labels: tuple[str, str] = ("recorded", "replayed")) -> DecisionDiff:
    """Compare decision sets ``a`` and ``b`` (tick index -> decision record)."""
    common = sorted(set(a) & set(b))
    out = []
    for t in common:
        da, db = a[t], b[t]
        fields = tuple(k for k in COMPARED if da.get(k) != db.get(k))
        if fields:
            out.append(TickDiff(t, da.get("frame"), fields, heading_change(da, db),
                                tuple(da["command"]), tuple(db["command"])))
    return DecisionDiff(len(common), tuple(out), tuple(sorted(set(a) - set(b))),
                        tuple(sorted(set(b) - set(a))), labels, tuple(common))
