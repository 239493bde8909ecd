"""The ``omnilab`` command: the main job, one challenge trial, the paper's Table 2, sweeps.

    omnilab demo --out out                    calibrate from a marker scene, then SPA with the camera
    omnilab challenge --method spa --seed 7 --perception camera --rrd run.rrd
    omnilab table2 --trials 200 [--perception exact|camera] [--workers N] [--scheduler ADDR] [--out DIR]
    omnilab sweep speed|timing|noise --trials 20 [--methods spa,apf] [--out DIR]

Every option is explained by ``omnilab <command> --help``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from omnilab import camera_cli
from omnilab.sim.challenge import PERCEPTIONS, TrialParams, TrialResult

METHOD_CHOICES = ("spa", "dwa_apf", "apf", "dwa", "straight")
DEMO_SEED = 7  # the demo's default layout


def _add_trial_options(p: argparse.ArgumentParser, defaults: TrialParams) -> None:
    g = p.add_argument_group("trial parameters (TrialParams)")
    g.add_argument("--time-limit", type=float, default=defaults.time_limit, metavar="S",
                   help="simulated seconds before a trial is a timeout (default %(default)s)")
    g.add_argument("--max-speed", type=float, default=defaults.max_speed, metavar="M_S",
                   help="translational speed limit of the planner in m/s (paper: 0.25; default %(default)s)")
    g.add_argument("--control-rate", type=float, default=defaults.control_rate, metavar="HZ",
                   help="planner/command rate in Hz (team: 10-50; default %(default)s)")
    g.add_argument("--fps", type=float, default=defaults.camera_fps, metavar="HZ",
                   help="camera (or range sensor) frame rate in Hz (team: 15; default %(default)s)")
    g.add_argument("--latency", type=float, default=defaults.latency, metavar="S",
                   help="capture-to-command latency in s (default %(default)s)")
    g.add_argument("--range-noise", type=float, default=defaults.range_noise, metavar="M",
                   help="exact mode: std of range noise in m (default %(default)s)")
    g.add_argument("--dropout", type=float, default=defaults.dropout, metavar="P",
                   help="exact mode: probability a scan line sees nothing (default %(default)s)")
    g.add_argument("--image-noise", type=float, default=defaults.image_noise, metavar="GREY",
                   help="camera mode: std of pixel noise in grey levels (default %(default)s)")
    g.add_argument("--lighting", type=float, default=defaults.lighting, metavar="A",
                   help="camera mode: uneven-lighting amplitude 0..0.8 (default %(default)s)")
    g.add_argument("--calibration", type=Path, default=None, metavar="FILE",
                   help="camera mode: calibration JSON the vision stage uses (e.g. one fitted in "
                        "notebook 01); default: the simulated camera's true model")


def _trial_params(args: argparse.Namespace, **extra: object) -> TrialParams:
    if getattr(args, "calibration", None) is not None and "calibration" not in extra:
        from omnilab.calibration import load_calibration

        extra["calibration"] = load_calibration(args.calibration)
    return TrialParams(time_limit=args.time_limit, max_speed=args.max_speed, control_rate=args.control_rate,
                       camera_fps=args.fps, latency=args.latency, range_noise=args.range_noise,
                       dropout=args.dropout, image_noise=args.image_noise, lighting=args.lighting,
                       **extra)  # type: ignore[arg-type]


def _methods(text: str) -> tuple[str, ...]:
    out = tuple(m.strip() for m in text.split(",") if m.strip())
    bad = [m for m in out if m not in METHOD_CHOICES]
    if bad or not out:
        raise argparse.ArgumentTypeError(f"unknown method(s) {bad}: choose from {', '.join(METHOD_CHOICES)}")
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="omnilab",
        description="SPA obstacle avoidance (Li et al. 2019) on a simulated omnidirectional robot "
                    "with a hyperbolic-mirror camera: the FIRA avoidance challenge and the paper's Table 2.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    d = TrialParams()

    p = sub.add_parser("demo", help="the main job: calibrate, then SPA in camera mode, .rrd + PNG",
                       description="Calibrate the camera from a rendered marker scene (the simulated camera "
                                   "is mounted slightly off the nominal model), then run SPA on a default "
                                   "layout in camera perception mode with the fitted calibration; print the "
                                   "trial's metrics, write DIR/demo.rrd (Rerun recording of the whole run) "
                                   "and DIR/demo_trajectory.png.")
    p.add_argument("--out", type=Path, default=Path("out"), metavar="DIR",
                   help="output directory (default %(default)s)")
    p.add_argument("--seed", type=int, default=DEMO_SEED, help="layout seed (default %(default)s)")
    p.add_argument("--method", choices=METHOD_CHOICES, default="spa", help="planner (default %(default)s)")
    p.add_argument("--image-every", type=int, default=3, metavar="K",
                   help="log every K-th camera frame as JPEG to keep the .rrd small (default %(default)s)")
    _add_trial_options(p, d)

    p = sub.add_parser("challenge", help="one avoidance-challenge trial",
                       description="Run one trial of one method on the layout of SEED and print its metrics.")
    p.add_argument("--method", choices=METHOD_CHOICES, default="spa", help="planner (default %(default)s)")
    p.add_argument("--seed", type=int, default=DEMO_SEED,
                   help="layout, simulator and sensor seed (default %(default)s)")
    p.add_argument("--perception", choices=PERCEPTIONS, default="exact",
                   help="exact: the simulator's ray cast; camera: render + vision (default %(default)s)")
    p.add_argument("--rrd", type=Path, default=None, metavar="FILE",
                   help="write a Rerun recording of every frame to FILE (open with: rerun FILE)")
    p.add_argument("--png", type=Path, default=None, metavar="FILE", help="write the trajectory as a PNG")
    p.add_argument("--image-every", type=int, default=1, metavar="K",
                   help="with --rrd, log every K-th camera frame (default %(default)s)")
    _add_trial_options(p, d)

    for name, help_ in (("table2", "the paper's Table 2: four methods on the same layouts"),
                        ("sweep", "Table 2 over a list of parameter sets (same seeds at each)")):
        p = sub.add_parser(name, help=help_, description=help_ + ". Writes CSV, markdown and PNG figures.")
        if name == "sweep":
            p.add_argument("kind", choices=("speed", "timing", "noise"),
                           help="speed: 0.25-1.0 m/s; timing: camera FPS x latency; noise: range noise")
        p.add_argument("--trials", type=int, default=200 if name == "table2" else 20, metavar="N",
                       help="layouts per method: seeds FIRST..FIRST+N-1 (default %(default)s)")
        p.add_argument("--first-seed", type=int, default=0, metavar="FIRST", help="first seed (default 0)")
        p.add_argument("--methods", type=_methods, default=("spa", "dwa_apf", "apf", "dwa"),
                       help="comma-separated methods (default spa,dwa_apf,apf,dwa)")
        p.add_argument("--perception", choices=PERCEPTIONS, default="exact",
                       help="perception mode (default %(default)s)")
        p.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local worker processes (default: all cores; 1 = no pool)")
        p.add_argument("--scheduler", default=None, metavar="ADDR",
                       help="run on this Dask scheduler (e.g. tcp://host:8786) instead of local processes")
        p.add_argument("--out", type=Path, default=Path("out"), metavar="DIR",
                       help="output directory (default %(default)s)")
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
        _add_trial_options(p, d)
    camera_cli.add_commands(sub)
    return parser


def print_metrics(result: TrialResult, file=None) -> None:
    """The trial's metrics, one per line, as ``name: value unit``."""
    file = file or sys.stdout
    m = result.metrics
    lines = [
        ("method", result.method, ""), ("perception", result.perception, ""), ("seed", result.seed, ""),
        ("outcome", result.outcome, ""), ("time", f"{m.time:.2f}", "s"),
        ("path_length", f"{m.path_length:.3f}", "m"),
        ("path_efficiency", f"{m.path_efficiency:.3f} ({m.efficiency_word})", ""),
        ("time_efficiency", f"{m.time_efficiency:.3f}", ""),
        ("turning_per_m", f"{m.turning_per_m:.3f} ({m.stability_word})", "rad/m"),
        ("heading_rate_rms", f"{m.heading_rate_rms:.3f}", "rad/s"),
        ("speed_change_rms", f"{m.speed_change_rms:.3f}", "m/s^2"),
        ("min_clearance", f"{m.min_clearance:.3f}", "m"), ("contacts", m.contacts, ""),
        ("max_impulse", f"{m.max_impulse:.3f}", "N*s"), ("final_distance", f"{m.final_distance:.3f}", "m"),
        ("frames", result.frames, ""), ("wall_time", f"{result.wall_time:.2f}", "s"),
        ("realtime_x", f"{m.time / max(result.wall_time, 1e-9):.1f}", "x"),
    ]
    for name, value, unit in lines:
        print(f"{name}: {value} {unit}".rstrip(), file=file)


def cmd_challenge(args: argparse.Namespace) -> int:
    from omnilab.sim.challenge import run_trial

    params = _trial_params(args)
    rec = None
    if args.rrd is not None:
        from omnilab import viz
        from omnilab.viz.challenge import demo_blueprint

        rec = viz.new_recording(f"challenge_{args.method}_{args.seed}", args.rrd)
        rec.send_blueprint(demo_blueprint())
    result = run_trial(args.seed, args.method, args.perception, params, rec=rec, log_image_every=args.image_every)
    print_metrics(result)
    if rec is not None:
        viz.close(rec)
        print(f"rerun recording: {args.rrd}")
    if args.png is not None:
        from omnilab.viz.challenge import plot_trajectories

        print(f"trajectory: {plot_trajectories([result], args.png)}")
    return 0


def demo_camera(nominal):
    """The demo's simulated camera: the nominal model mounted a little off (centre +4/-3 px,
    focal length +2 %, 0.6 degree tilt), so the calibration has something to find."""
    return nominal.replace(cx=nominal.cx + 4.0, cy=nominal.cy - 3.0, f_px=nominal.f_px * 1.02,
                           tilt_x=float(np.radians(0.6)))


def cmd_demo(args: argparse.Namespace) -> int:
    from omnilab import viz
    from omnilab.calibration import load_calibration
    from omnilab.calibration_fit import MARKER_RADIUS, calibrate_from_scene, default_markers
    from omnilab.sim.challenge import run_trial
    from omnilab.sim.render import render_marker_scene
    from omnilab.viz.challenge import demo_blueprint, log_calibration_scene, plot_trajectories

    t0 = time.perf_counter()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    rrd = out / "demo.rrd"
    rec = viz.new_recording("demo", rrd)
    rec.send_blueprint(demo_blueprint())
    # 1. Calibrate: a rendered marker scene seen by the (slightly mis-mounted) camera.
    nominal = load_calibration()
    truth = demo_camera(nominal)
    markers = default_markers()
    scene = render_marker_scene(truth, markers, MARKER_RADIUS)
    fit = calibrate_from_scene(scene.image, markers, nominal, fit_tilt=True)
    print(f"calibration: {fit.summary()}")
    if not fit.success:
        print(f"calibration failed: {fit.message}", file=sys.stderr)
        return 1
    log_calibration_scene(rec, scene.image, fit, markers)
    # 2. SPA in camera mode, seeing through the fitted calibration.
    params = _trial_params(args, calibration=fit.calibration, camera_calibration=truth)
    result = run_trial(args.seed, args.method, "camera", params, rec=rec, log_image_every=args.image_every)
    print_metrics(result)
    viz.close(rec)
    png = plot_trajectories([result], out / "demo_trajectory.png",
                            title=f"demo: {result.method}, camera perception, seed {result.seed}: {result.outcome}")
    print(f"rerun recording: {rrd} ({rrd.stat().st_size / 1e6:.1f} MB; open with: rerun {rrd})")
    print(f"trajectory: {png}")
    print(f"demo_wall_time: {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_table2(args: argparse.Namespace, sweep_kind: str | None = None) -> int:
    from omnilab.sim import challenge as ch
    from omnilab.table2 import sweep, table2, write_table2

    params = _trial_params(args)
    seeds = list(range(args.first_seed, args.first_seed + args.trials))
    t0 = time.perf_counter()
    if sweep_kind is None:
        table = table2(args.methods, perception=args.perception, seeds=seeds, workers=args.workers,
                       scheduler_address=args.scheduler, params=params, progress=not args.no_progress)
        paths = write_table2(table, args.out)
        print(table.to_markdown())
        for k, v in paths.items():
            print(f"{k}: {v}")
        print(f"ordering by success rate: {' > '.join(table.ordering())}")
        print(f"table2_wall_time: {time.perf_counter() - t0:.1f} s")
        return 130 if table.interrupted else 0
    points = {"speed": ch.speed_sweep, "timing": ch.timing_sweep, "noise": ch.noise_sweep}[sweep_kind](base=params)
    tables = sweep(points, args.methods, seeds, args.perception, workers=args.workers,
                   scheduler_address=args.scheduler, progress=not args.no_progress)
    for label_, table in tables:
        safe = label_.replace("=", "").replace(",", "_")
        write_table2(table, args.out, stem=f"sweep_{sweep_kind}_{safe}", figures=False)
        rates = ", ".join(f"{r.method} {100 * r.success_rate:.0f} % ({_fmt_time(r.time_mean)})" for r in table.rows)
        print(f"{label_}: {rates}")
    print(f"sweep_wall_time: {time.perf_counter() - t0:.1f} s")
    return 130 if tables and tables[0][1].interrupted else 0


def _fmt_time(t: float) -> str:
    return "no success" if not np.isfinite(t) else f"{t:.1f} s"


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if hasattr(args, "camera_handler"):
        return args.camera_handler(args)
    if args.command == "demo":
        return cmd_demo(args)
    if args.command == "challenge":
        return cmd_challenge(args)
    if args.command == "table2":
        return cmd_table2(args)
    return cmd_table2(args, sweep_kind=args.kind)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
