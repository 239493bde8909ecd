"""The paper's Table 2, reproduced: the four methods on the same layouts, side by side with it.

Per method: the mean and standard deviation of time and distance, and the stability and
efficiency numbers, over the successful trials (as the paper reports them for the runs that
arrived; "Fail"/"Worst" when none arrived), the success rate with its 95 % Wilson
score interval, contacts, minimum clearance, stability and efficiency (numbers and the paper's
words, :mod:`omnilab.sim.metrics`), next to the paper's values (20 real trials each).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from omnilab.sim.challenge import (
    TrialBatch,
    TrialParams,
    TrialResult,
    run_jobs,
    sweep_jobs,
    trial_jobs,
)
from omnilab.sim.metrics import WORDS, efficiency_word, stability_word

METHODS = ("spa", "dwa_apf", "apf", "dwa")
LABELS = (("spa", "SPA"), ("dwa_apf", "DWA+APF"), ("apf", "APF"), ("dwa", "DWA"))
Z95 = 1.959963984540054  # two-sided 95 % normal quantile


@dataclass(frozen=True)
class PaperRow:
    """One column of the paper's Table 2 (None = "Fail")."""

    method: str
    time: float | None  # s
    distance: float | None  # m
    stability: str
    efficiency: str
    success_rate: float  # 1


PAPER_TABLE2 = (
    PaperRow("spa", 19.0, 4.75, "Excellent", "Excellent", 0.95),
    PaperRow("dwa_apf", 21.0, 5.25, "Great", "Great", 0.90),
    PaperRow("apf", 24.0, 6.00, "Bad", "Good", 0.40),
    PaperRow("dwa", None, None, "Worst", "Worst", 0.0),
)


def label(method: str) -> str:
    return dict(LABELS).get(method, method)


def paper_row(method: str) -> PaperRow | None:
    return next((r for r in PAPER_TABLE2 if r.method == method), None)


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (lo, hi) of a binomial proportion; (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes must lie in [0, n={n}], got {successes}")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class Table2Row:
    """One method's line of the reproduced table."""

    method: str
    n: int  # trials
    successes: int
    success_rate: float  # 1
    success_lo: float  # 1, 95 % Wilson interval
    success_hi: float  # 1
    time_mean: float  # s, successful trials (nan if none)
    time_std: float  # s
    distance_mean: float  # m, successful trials
    distance_std: float  # m
    contact_rate: float  # 1, share of trials that touched something
    max_impulse_mean: float  # N*s, mean of each touching trial's hardest contact (0 if none)
    boundary_rate: float  # 1, share of trials that crossed a boundary line
    stuck_rate: float  # 1, share of trials that stalled (see TrialParams.stall_time)
    timeout_rate: float  # 1
    clearance_median: float  # m, median over trials of the minimum clearance
    turning_per_m: float  # rad/m, mean over successful trials (stability)
    heading_rate_rms: float  # rad/s, mean over successful trials (stability)
    speed_change_rms: float  # m/s^2, mean over successful trials (stability)
    path_efficiency: float  # 1, mean over successful trials (efficiency)
    time_efficiency: float  # 1, mean over successful trials
    stability: str
    efficiency: str


def _mean_std(x: list[float]) -> tuple[float, float]:
    if not x:
        return float("nan"), float("nan")
    a = np.asarray(x, dtype=float)
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0


def aggregate(method: str, results: Sequence[TrialResult]) -> Table2Row:
    """One method's row from its trials."""
    n = len(results)
    ok = [r for r in results if r.success]
    k = len(ok)
    lo, hi = wilson_interval(k, n)
    t_mean, t_std = _mean_std([r.metrics.time for r in ok])
    d_mean, d_std = _mean_std([r.metrics.path_length for r in ok])
    touched = [r for r in results if r.metrics.contacts > 0]
    def mean_ok(name: str) -> float:
        return float(np.mean([getattr(r.metrics, name) for r in ok])) if ok else float("nan")

    turn, h, s = mean_ok("turning_per_m"), mean_ok("heading_rate_rms"), mean_ok("speed_change_rms")
    pe = float(np.mean([r.metrics.path_efficiency for r in ok])) if ok else float("nan")
    te = float(np.mean([r.metrics.time_efficiency for r in ok])) if ok else float("nan")
    rate = k / n if n else 0.0
    return Table2Row(
        method=method, n=n, successes=k, success_rate=rate, success_lo=lo, success_hi=hi,
        time_mean=t_mean, time_std=t_std, distance_mean=d_mean, distance_std=d_std,
        contact_rate=len(touched) / n if n else 0.0,
        max_impulse_mean=float(np.mean([r.metrics.max_impulse for r in touched])) if touched else 0.0,
        boundary_rate=sum(r.outcome == "boundary" for r in results) / n if n else 0.0,
        stuck_rate=sum(r.outcome == "stuck" for r in results) / n if n else 0.0,
        timeout_rate=sum(r.outcome == "timeout" for r in results) / n if n else 0.0,
        clearance_median=float(np.median([r.metrics.min_clearance for r in results])) if n else float("nan"),
        turning_per_m=turn, heading_rate_rms=h, speed_change_rms=s, path_efficiency=pe,
        time_efficiency=te, stability=stability_word(turn, k > 0), efficiency=efficiency_word(pe, k > 0),
    )


@dataclass(frozen=True, eq=False)
class Table2:
    """The reproduced table: one row per method, the trials behind it and how they were run."""

    rows: tuple[Table2Row, ...]
    perception: str
    params: TrialParams
    seeds: tuple[int, ...]
    batch: TrialBatch

    @property
    def interrupted(self) -> bool:
        return self.batch.interrupted

    def row(self, method: str) -> Table2Row:
        return next(r for r in self.rows if r.method == method)

    def results(self, method: str) -> tuple[TrialResult, ...]:
        return tuple(r for r in self.batch.results if r.method == method)

    def ordering(self) -> tuple[str, ...]:
        """Methods from the highest success rate to the lowest (ties keep the table order)."""
        return tuple(r.method for r in sorted(self.rows, key=lambda r: -r.success_rate))

    def to_markdown(self) -> str:
        return table2_markdown(self)


def table_from_results(results: Sequence[TrialResult], methods: Sequence[str] = METHODS,
                       perception: str = "exact", params: TrialParams | None = None,
                       batch: TrialBatch | None = None) -> Table2:
    """Aggregate finished trials (any order) into a :class:`Table2`."""
    rows = tuple(aggregate(m, [r for r in results if r.method == m]) for m in methods)
    seeds = tuple(sorted({r.seed for r in results}))
    batch = batch or TrialBatch(tuple(), tuple(results), False, 0.0, len(results))
    return Table2(rows, perception, params or TrialParams(), seeds, batch)


def table2(methods: Sequence[str] = METHODS, n_trials: int = 20, perception: str = "exact",
           seeds: Sequence[int] | None = None, workers: int | None = None,
           scheduler_address: str | None = None, params: TrialParams | None = None,
           progress: bool | None = None) -> Table2:
    """Run every method on the same ``n_trials`` layouts (``seeds``, default 0..n-1) and
    aggregate. Local processes by default (``workers``), a Dask cluster with
    ``scheduler_address``. Ctrl-C keeps the finished trials (``Table2.interrupted``)."""
    seeds = tuple(int(s) for s in (range(n_trials) if seeds is None else seeds))
    params = params or TrialParams()
    jobs = trial_jobs(methods, seeds, perception, params)
    batch = run_jobs(jobs, workers=workers, scheduler_address=scheduler_address, progress=progress,
                     desc=f"table2 {perception}")
    return table_from_results(batch.results, methods, perception, params, batch)


def sweep(points: Sequence[tuple[str, TrialParams]], methods: Sequence[str] = METHODS,
          seeds: Sequence[int] = range(20), perception: str = "exact", workers: int | None = None,
          scheduler_address: str | None = None, progress: bool | None = None) -> tuple[tuple[str, Table2], ...]:
    """A sweep: every (label, parameter set) of ``points`` (e.g. :func:`~omnilab.sim.challenge.speed_sweep`)
    run on the same ``seeds``, all trials in one parallel batch; one :class:`Table2` per point."""
    seeds = tuple(int(s) for s in seeds)
    batch = run_jobs(sweep_jobs(points, methods, seeds, perception), workers=workers,
                     scheduler_address=scheduler_address, progress=progress, desc="sweep")
    out = []
    for label_, p in points:
        pairs = [(j, r) for j, r in zip(batch.jobs, batch.results) if j.tag == label_]
        part = TrialBatch(tuple(j for j, _ in pairs), tuple(r for _, r in pairs), batch.interrupted,
                          batch.wall_time, len(methods) * len(seeds))
        out.append((label_, table_from_results(part.results, methods, perception, p, part)))
    return tuple(out)


def _fmt(x: float, digits: int = 2) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _pct(rate: float) -> str:
    """A rate (0..1) in per cent with one decimal where it has one: 199/200 is "99.5", never
    rounded up to "100"."""
    text = f"{100 * rate:.1f}"
    return text[:-2] if text.endswith(".0") else text


def table2_markdown(table: Table2) -> str:
    """The table as markdown: ours (mean +- std, Wilson 95 % interval) beside the paper's."""
    head = ["", *(label(r.method) for r in table.rows)]
    lines = []

    def add(name: str, cells: list[str]) -> None:
        lines.append("| " + " | ".join([name, *cells]) + " |")

    add(head[0], head[1:])
    lines.append("|" + "---|" * len(head))
    paper = [paper_row(r.method) for r in table.rows]
    add("Time (s), ours", [f"{_fmt(r.time_mean, 1)} +- {_fmt(r.time_std, 1)}" if r.successes else "Fail"
                           for r in table.rows])
    add("Time (s), paper", [("Fail" if p.time is None else f"{p.time:g}") if p else "" for p in paper])
    add("Distance (m), ours", [f"{_fmt(r.distance_mean)} +- {_fmt(r.distance_std)}" if r.successes else "Fail"
                               for r in table.rows])
    add("Distance (m), paper", [("Fail" if p.distance is None else f"{p.distance:.2f}") if p else ""
                                for p in paper])
    add("Stability, ours", [f"{r.stability} ({_fmt(r.turning_per_m)} rad/m)" for r in table.rows])
    add("Stability, paper", [p.stability if p else "" for p in paper])
    add("Efficiency, ours", [f"{r.efficiency} ({_fmt(r.path_efficiency)})" for r in table.rows])
    add("Efficiency, paper", [p.efficiency if p else "" for p in paper])
    add("Success rate, ours", [f"{_pct(r.success_rate)} % [{100 * r.success_lo:.0f}, {100 * r.success_hi:.0f}]"
                               f" ({r.successes}/{r.n})" for r in table.rows])
    add("Success rate, paper", [f"{100 * p.success_rate:.0f} % (n=20)" if p else "" for p in paper])
    add("Contact / boundary / stuck / timeout", [
        f"{_pct(r.contact_rate)} / {_pct(r.boundary_rate)} / {_pct(r.stuck_rate)} / {_pct(r.timeout_rate)} %"
        for r in table.rows])
    add("Min clearance (m), median", [_fmt(r.clearance_median, 3) for r in table.rows])
    add("Heading-rate RMS (rad/s)", [_fmt(r.heading_rate_rms) for r in table.rows])
    add("Speed-change RMS (m/s^2)", [_fmt(r.speed_change_rms) for r in table.rows])
    p = table.params
    note = (f"\n{table.perception} perception, {len(table.seeds)} layouts per method, "
            f"max speed {p.max_speed:g} m/s, control {p.control_rate:g} Hz, frames {p.camera_fps:g} Hz, "
            f"latency {p.latency:g} s, time limit {p.time_limit:g} s, stuck after {p.stall_time:g} s within "
            f"{p.stall_distance:g} m. Success interval: 95 % Wilson. "
            f"Words: {', '.join(WORDS)} (omnilab.sim.metrics).")
    if table.interrupted:
        note += f" INTERRUPTED: {len(table.batch.results)} of {table.batch.requested} trials finished."
    return "\n".join(lines) + "\n" + note + "\n"


def write_csv(table: Table2, path: str | Path) -> Path:
    """One line per method: our numbers and the paper's."""
    path = Path(path)
    names = [f.name for f in fields(Table2Row)]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*names, "perception", "paper_time", "paper_distance", "paper_stability",
                    "paper_efficiency", "paper_success_rate"])
        for r in table.rows:
            p = paper_row(r.method)
            d = asdict(r)
            w.writerow([*(d[k] for k in names), table.perception,
                        *(("", "", "", "", "") if p is None else
                          ("" if p.time is None else p.time, "" if p.distance is None else p.distance,
                           p.stability, p.efficiency, p.success_rate))])
    return path


def write_trials_csv(results: Sequence[TrialResult], path: str | Path) -> Path:
    """One line per trial: seed, method, outcome and the metrics."""
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        names = None
        for r in results:
            d = asdict(r.metrics)
            if names is None:
                names = list(d)
                w.writerow(["seed", "method", "perception", "outcome", *names, "wall_time"])
            w.writerow([r.seed, r.method, r.perception, r.outcome, *(d[k] for k in names), r.wall_time])
    return path


def write_table2(table: Table2, out_dir: str | Path, stem: str = "table2", figures: bool = True) -> dict[str, Path]:
    """CSV, markdown, per-trial CSV and (optionally) the two figures into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "csv": write_csv(table, out / f"{stem}_{table.perception}.csv"),
        "trials": write_trials_csv(table.batch.results, out / f"{stem}_{table.perception}_trials.csv"),
    }
    md = out / f"{stem}_{table.perception}.md"
    md.write_text(table2_markdown(table))
    paths["markdown"] = md
    if figures and table.batch.results:
        from omnilab.viz.challenge import plot_success_rates, plot_trajectories

        seed = table.seeds[0]
        per_method = {m: next((r for r in table.results(m) if r.seed == seed), None) for m in
                      (r.method for r in table.rows)}
        paths["trajectories"] = plot_trajectories(
            [r for r in per_method.values() if r is not None], out / f"{stem}_{table.perception}_trajectories.png")
        paths["success"] = plot_success_rates(table, out / f"{stem}_{table.perception}_success.png")
    return paths
