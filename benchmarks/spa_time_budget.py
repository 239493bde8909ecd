"""Where SPA's time goes: per trial, the time over the straight-run limit split by what held the speed
below the commanded one, and what the failures are (issue 26).

Each control tick's shortfall ``(v_max - v) dt / v_max`` (s) is split along the chain from the
IDWA's speed rules to the base's velocity: the IDWA rule that set the decided speed (the lowest
of its caps: ``slow_zone`` or ``free_run``, ``braking`` (the cone cap), ``turn``, ``goal``,
``blocked``), then what the face guard, the APF, the velocity window (``window``: the
acceleration limit, also the start) and the base's lag (``lag``: the measured velocity behind
the command) took off. Over a trial ``time = path / v_max + sum of the shortfalls``, so the time
over the straight-run limit is the detour ``(path - D) / v_max`` plus the shortfalls less the
limit's own ``v_max / a`` (the start and the stop). Exact sensor, one process.

    .venv/bin/python benchmarks/spa_time_budget.py --config data/runs/spa_base_1.0.yaml [--first-seed 1000]
        [--trials 100] [--speed 1.0]

Ends with ``time_ratio``, ``success``, the detour and each part's mean over the successes (s) one a line.
"""

from __future__ import annotations

import argparse
import math
import os
from collections import Counter

import numpy as np

from omnilab.loop import Hook, Step
from omnilab.planning.idwa import stages, wrap
from omnilab.runfile import RunConfig, load_run_config
from omnilab.sim.trial import run_trial
from omnilab.tune.sim import straight_run_time

RULES = ("cruise", "free_run", "slow_zone", "braking", "turn", "goal", "blocked", "at_goal")  # ties: the first
AFTER = ("guard", "apf", "window", "lag")


class Budget(Hook):
    """Per tick: the IDWA rule that set the speed and the speeds down the chain (m/s)."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg, self.p, self.ticks = cfg, cfg.planner.idwa, []

    def caps(self, d, v_now: np.ndarray, dt: float) -> dict[str, float]:
        """The IDWA's speed caps of this tick (m/s), as idwa_plan computes them."""
        p, lim, cruise = self.p, self.cfg.limits, min(self.cfg.speed, self.cfg.limits.max_speed)
        speed_now = math.hypot(v_now[0], v_now[1])
        decel, reaction = p.braking.brake_fraction * lim.max_accel, dt + p.braking.latency
        out = {"cruise": cruise}
        if p.path_speed.rule == "free_run":
            out["free_run"] = max(p.min_speed, stages.braking_speed(d.free_run - p.path_speed.stop_gap, decel,
                                                                    reaction))
        else:
            slow, _ = stages.braking_distances(p.braking, p.slow_distance, p.near_distance, p.far_distance, cruise,
                                               speed_now, decel, reaction)
            frac = min(max((d.ahead_distance - p.stop_distance) / (slow - p.stop_distance), 0.0), 1.0)
            out["slow_zone"] = p.min_speed + (p.speed - p.min_speed) * frac
            if p.braking.rule == "braking":
                out["braking"] = max(p.min_speed, stages.braking_speed(d.ahead_distance - p.stop_distance, decel,
                                                                       reaction))
        if p.speed_drops.turn_time > 0 and speed_now > 1e-6:
            delta = wrap(d.theta_Vnew - math.atan2(v_now[1], v_now[0]))
            out["turn"] = max(p.min_speed, stages.turn_speed(delta, decel, p.speed_drops.turn_time))
        if p.speed_drops.goal_slowdown:
            out["goal"] = stages.braking_speed(d.goal_distance, decel, reaction)
        if d.fallback in ("blocked ahead", "at goal"):
            out["blocked" if d.fallback == "blocked ahead" else "at_goal"] = 0.0
        return out

    def step(self, step: Step) -> None:
        if step.result is None:
            return
        rec = step.result.plan.debug
        d, v_now = rec.inner, step.tick.velocity_robot
        caps = self.caps(d, v_now, step.tick.period)
        rule = min(caps, key=lambda k: (caps[k], RULES.index(k)))
        self.ticks.append((step.tick.time, rule, d.speed, float(np.hypot(*d.v_desired)),
                           float(np.hypot(*rec.v_protected)), float(np.hypot(*rec.command[:2])),
                           float(math.hypot(v_now[0], v_now[1])), d.fallback))


def budget(cfg: RunConfig) -> dict:
    """One trial's outcome, time ratio and its parts (s)."""
    hook = Budget(cfg)
    res = run_trial(cfg, hooks=[hook])
    v, dt = cfg.speed, 1.0 / cfg.timing.control_rate
    m = res.metrics
    parts = dict.fromkeys((*RULES, *AFTER), 0.0)
    for _, rule, s_dec, s_guard, s_apf, s_cmd, s_act, _ in hook.ticks:
        parts[rule] += dt * (v - s_dec) / v
        for name, hi, lo in (("guard", s_dec, s_guard), ("apf", s_guard, s_apf), ("window", s_apf, s_cmd),
                             ("lag", s_cmd, s_act)):
            parts[name] += dt * (hi - lo) / v
    xy = res.poses[:, :2]
    path = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    limit = straight_run_time(m.straight_distance, v, cfg.limits.max_accel)
    out = {"seed": cfg.seed, "outcome": res.outcome, "ratio": m.time / limit if res.success else math.nan,
           "detour": (path - m.straight_distance) / v, "parts": parts}
    if res.contacts:
        c = res.contacts[0]
        before = [t for t in hook.ticks if t[0] <= c.time + 1e-9]
        last = before[-1] if before else None
        out["contact"] = (f"{c.kind} {c.obstacle} at {c.time:.2f} s, {c.speed:.2f} m/s; last decision: "
                          + (f"{last[1]} cap, decided {last[2]:.2f}, sent {last[5]:.2f} m/s {last[7]}".strip()
                             if last else "none"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True, help="the run file")
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--speed", type=float, default=None, help="m/s (default: the run file's)")
    args = ap.parse_args()
    print(f"# load {os.getloadavg()}")
    cfg = load_run_config(args.config, [("speed", args.speed)] if args.speed else [])
    rows = [budget(cfg.with_seed(s)) for s in range(args.first_seed, args.first_seed + args.trials)]
    ok = [r for r in rows if r["outcome"] == "success"]
    print(f"# {args.config} at {cfg.speed:g} m/s, seeds {args.first_seed}-{args.first_seed + args.trials - 1}: "
          f"{dict(Counter(r['outcome'] for r in rows))}")
    for r in rows:
        if r["outcome"] != "success":
            print(f"# failure {r['seed']}: {r['outcome']}, {r.get('contact', '')}")
    ratios = np.array([r["ratio"] for r in ok])
    print(f"# time ratio percentiles 10/50/90: {np.percentile(ratios, [10, 50, 90]).round(3).tolist()}")
    print(f"# load {os.getloadavg()}")
    print(f"success: {100 * len(ok) / len(rows):.1f} %")
    print(f"time_ratio: {ratios.mean():.3f} x")
    print(f"detour: {np.mean([r['detour'] for r in ok]):.3f} s")
    for k in (*RULES, *AFTER):
        if k != "cruise":
            print(f"{k}: {np.mean([r['parts'][k] for r in ok]):.3f} s")


if __name__ == "__main__":
    main()
