"""Accuracy of the vision stage against the synthetic camera's ray-cast truth.

Many random layouts (``generate_layout`` with seeds 0..N-1) and random poses inside the corridor
(any heading; the robot's footprint clear of every box). For every scan line with an obstacle in
view (true range finite, within max_range) and seen by vision, the range error; per distance band
the mean absolute error and the 95th percentile. Lines that report an obstacle where the truth
has none are false obstacles; the reverse are misses.

"Grazing" lines: the true range changes within half a pixel's width to either side of the line
(the line passes a box corner within half a pixel, at the nearer of the true and the measured
range), so a pixel-sampled scan line may legitimately see the other case (e.g. the corner of a
near box instead of the far box behind it). They are counted in the main table and listed separately.

Run: .venv/bin/python benchmarks/vision_accuracy.py  [--layouts N] [--poses K] [--min-hit-run 2]
     [--method adaptive_grey]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from omnilab.calibration import load_calibration
from omnilab.geometry import Pose2
from omnilab.sim.field import exact_ranges, generate_layout
from omnilab.sim.render import OmniCamera, RenderOptions
from omnilab.vision import Vision, VisionParams

BANDS = ((0.0, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 4.0))
DEGRADED = RenderOptions(noise_std=8.0, blur_sigma=1.0, lighting=0.4)


def free_pose(layout, rng: np.random.Generator, clearance: float = 0.4) -> Pose2:
    """A random pose in the corridor whose centre is ``clearance`` m from every box."""
    fs = layout.field
    while True:
        pose = Pose2(rng.uniform(fs.start_x, fs.destination_x), rng.uniform(-fs.boundary_y + 0.3, fs.boundary_y - 0.3),
                     rng.uniform(-np.pi, np.pi))
        r, _ = exact_ranges(layout, pose, np.linspace(-np.pi, np.pi, 181, endpoint=False), max_range=10.0)
        if r.min() > clearance:
            return pose


def grazing(layout, pose: Pose2, angles: np.ndarray, truth: np.ndarray, seen: np.ndarray, cal,
            max_range: float) -> np.ndarray:
    """(N,) True where the truth changes within half a pixel (laterally) of the line, half a pixel
    taken at the nearer of the true and the measured range."""
    d = np.minimum(np.where(np.isfinite(truth), truth, max_range), np.where(np.isfinite(seen), seen, max_range))
    r_px = np.maximum(cal.radius_for_floor_distance(d), cal.inner_radius_px)
    delta = 0.5 / r_px  # rad, half a pixel at the line's radius
    out = np.zeros(angles.shape, dtype=bool)
    for s in (-1.0, 1.0):
        t, _ = exact_ranges(layout, pose, angles + s * delta, max_range)
        differ = np.isfinite(t) != np.isfinite(truth)
        both = np.isfinite(t) & np.isfinite(truth)
        differ[both] |= np.abs(t[both] - truth[both]) > 0.05
        out |= differ
    return out


def near_edge(layout, pose: Pose2, angles: np.ndarray, max_range: float, tol: float = np.deg2rad(1.0)) -> np.ndarray:
    """(N,) True where an obstacle lies within ``tol`` rad of the line (within max_range)."""
    out = np.zeros(angles.shape, dtype=bool)
    for s in np.linspace(-tol, tol, 9):
        out |= np.isfinite(exact_ranges(layout, pose, angles + s, max_range)[0])
    return out


def evaluate(options: RenderOptions, params: VisionParams, n_layouts: int, n_poses: int, seed: int = 0) -> dict:
    cal = load_calibration()
    vision = Vision(cal, params)
    rng = np.random.default_rng(seed)
    err, true, graze_hit = [], [], []
    false_all = false_clean = false_open = miss_all = miss_clean = lines = 0
    b_err = []
    for k in range(n_layouts):
        layout = generate_layout(k)
        cam = OmniCamera(cal, layout, RenderOptions(noise_std=options.noise_std, blur_sigma=options.blur_sigma,
                                                     lighting=options.lighting, seed=1000 + k))
        for _ in range(n_poses):
            pose = free_pose(layout, rng)
            frame = cam.render(pose)
            scan = vision.process(frame.image).scan
            t, m = frame.true_ranges, scan.ranges
            g = grazing(layout, pose, frame.angles, t, m, cal, params.max_range)
            seen, real = np.isfinite(m), np.isfinite(t)
            both = seen & real
            err.append(m[both] - t[both])
            true.append(t[both])
            graze_hit.append(g[both])
            false_all += int((seen & ~real).sum())
            false_clean += int((seen & ~real & ~g).sum())
            false_open += int((seen & ~real & ~near_edge(layout, pose, frame.angles, params.max_range)).sum())
            miss_all += int((~seen & real).sum())
            miss_clean += int((~seen & real & ~g).sum())
            lines += t.size
            bb = np.isfinite(scan.boundary) & np.isfinite(frame.true_boundary)
            b_err.append(scan.boundary[bb] - frame.true_boundary[bb])
    e, t, g = np.concatenate(err), np.concatenate(true), np.concatenate(graze_hit)
    return dict(e=e, t=t, g=g, false_all=false_all, false_clean=false_clean, false_open=false_open, miss_all=miss_all,
                miss_clean=miss_clean, lines=lines, frames=n_layouts * n_poses, b=np.concatenate(b_err))


def table(name: str, r: dict) -> list[tuple[str, float, str]]:
    e, t, g = r["e"], r["t"], r["g"]
    print(f"\n{name}: {r['frames']} frames, {r['lines']} scan lines, {e.size} lines with an obstacle seen")
    print(f"{'band':>8} {'lines':>6} {'mean|e| cm':>10} {'p95|e| cm':>10} {'bias cm':>8} "
          f"{'| clean:':>8} {'lines':>6} {'mean|e| cm':>10} {'p95|e| cm':>10}")
    sfx = "" if name == "clean" else "_" + name
    out = []
    for lo, hi in BANDS + ((0.0, 1.5), (0.0, 2.5)):
        s = (t >= lo) & (t < hi)
        c = s & ~g
        if not s.any():
            continue
        a, ac = np.abs(e[s]) * 100, np.abs(e[c]) * 100
        print(f"{lo:.0f}-{hi:g} m {s.sum():6d} {a.mean():10.2f} {np.percentile(a, 95):10.2f} {e[s].mean() * 100:8.2f} "
              f"{'':>8} {c.sum():6d} {ac.mean():10.2f} {np.percentile(ac, 95):10.2f}")
        band = f"{lo:g}-{hi:g}m"
        out.append((f"range_err_mean_cm_{band}{sfx}", a.mean(), "cm"))
        if (lo, hi) in BANDS[:3]:
            out.append((f"range_err_p95_cm_{band}{sfx}", float(np.percentile(a, 95)), "cm"))
    print(f"false obstacle lines: {r['false_all']} ({r['false_clean']} not grazing a box corner; "
          f"{r['false_open']} farther than 1 deg from every obstacle, i.e. on open floor); "
          f"missed lines: {r['miss_all']} ({r['miss_clean']} not grazing)")
    b = np.abs(r["b"]) * 100
    print(f"boundary lines: {b.size}, mean |e| {b.mean():.2f} cm, p95 {np.percentile(b, 95):.2f} cm")
    out += [(f"false_obstacle_lines{sfx}", r["false_all"], "lines"),
            (f"false_obstacle_lines_not_grazing{sfx}", r["false_clean"], "lines"),
            (f"false_obstacle_lines_open_floor{sfx}", r["false_open"], "lines"),
            (f"missed_obstacle_lines{sfx}", r["miss_all"], "lines"),
            (f"missed_obstacle_lines_not_grazing{sfx}", r["miss_clean"], "lines"),
            (f"boundary_err_mean_cm{sfx}", b.mean(), "cm")]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layouts", type=int, default=60)
    ap.add_argument("--poses", type=int, default=4)
    ap.add_argument("--min-hit-run", type=int, default=1, help="VisionParams.min_hit_run (1: first pixel)")
    ap.add_argument("--method", default="hsv", choices=("hsv", "adaptive_grey"), help="obstacle_method")
    args = ap.parse_args()
    t0 = time.perf_counter()
    params = VisionParams(min_hit_run=args.min_hit_run, obstacle_method=args.method)
    print(f"VisionParams: min_hit_run={params.min_hit_run}, obstacle_method={params.obstacle_method}")
    heads = table("clean", evaluate(RenderOptions(), params, args.layouts, args.poses))
    heads += table("degraded", evaluate(DEGRADED, params, args.layouts, args.poses))
    print(f"\n(degraded = noise_std {DEGRADED.noise_std} grey levels, blur_sigma {DEGRADED.blur_sigma} px, "
          f"lighting {DEGRADED.lighting}; {time.perf_counter() - t0:.0f} s)\n")
    for name, value, unit in heads:
        print(f"{name}: {value:.2f} {unit}" if isinstance(value, float) else f"{name}: {value} {unit}")


if __name__ == "__main__":
    main()
