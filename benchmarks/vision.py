"""Speed of the vision stage on one core: median ms per 659 x 493 frame, and the ratios against the
same stage with the noise filter run on the whole region of interest: OpenCV's labelling
(``filter="label"``, the readable form) and the literal (pure-Python queue) BFS.

Frames are rendered by the synthetic camera over random layouts and poses (clean and degraded),
and by the realistic camera preset (``omnilab.sim.camera_presets``) for the stage with a
self-mask (the calibration ``omnilab camera setup`` makes from 12 frames: mirror rod, struts and
an irregular body masked, per-line start radii, unusable lines). The load average is printed
with the figures: the machine may be shared.

Run: .venv/bin/python benchmarks/vision.py  [--frames N] [--repeats K]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import cv2
import numpy as np
from vision_accuracy import DEGRADED, free_pose  # noqa: E402  (benchmarks/ is on sys.path when run)

from omnilab.calibration import load_calibration
from omnilab.sim.camera_presets import (
    realistic_calibration,
    realistic_options,
    realistic_vision_calibration,
    realistic_vision_params,
)
from omnilab.sim.field import generate_layout
from omnilab.sim.render import OmniCamera, RenderOptions
from omnilab.vision import STAGES, Vision, VisionParams


def frames(n: int) -> list[np.ndarray]:
    cal = load_calibration()
    rng = np.random.default_rng(5)
    out = []
    for k in range(n):
        layout = generate_layout(100 + k)
        opts = DEGRADED if k % 2 else RenderOptions()
        cam = OmniCamera(cal, layout, RenderOptions(noise_std=opts.noise_std, blur_sigma=opts.blur_sigma,
                                                     lighting=opts.lighting, seed=k))
        out.append(cam.render(free_pose(layout, rng)).image)
    return out


def realistic_frames(n: int) -> list[np.ndarray]:
    cal = realistic_calibration()
    rng = np.random.default_rng(6)
    out = []
    for k in range(n):
        layout = generate_layout(200 + k)
        cam = OmniCamera(cal, layout, realistic_options(seed=k))
        out.append(cam.render(free_pose(layout, rng)).image)
    return out


def time_stage(vision: Vision, images: list[np.ndarray], repeats: int) -> tuple[float, dict[str, float], float]:
    """Median wall time (s) per frame over ``repeats`` passes, median per-stage times, and the
    median CPU time (s) per frame (``time.process_time``: less disturbed by other processes on a
    shared machine)."""
    for img in images[:2]:
        vision.process(img)  # warm up (tables are cached at construction already)
    totals, cpu, stages = [], [], {s: [] for s in STAGES}
    for _ in range(repeats):
        for img in images:
            c0 = time.process_time()
            t0 = time.perf_counter()
            res = vision.process(img)
            totals.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            for s in STAGES:
                stages[s].append(res.timings[s])
    return statistics.median(totals), {s: statistics.median(v) for s, v in stages.items()}, statistics.median(cpu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=25)
    args = ap.parse_args()
    cv2.setNumThreads(1)  # one core
    cal = load_calibration()
    images = frames(args.frames)
    fast = Vision(cal, VisionParams())
    t0 = time.perf_counter()
    fast.process(images[0])  # the compiled line search: compiled now, or loaded from numba's cache
    print(f"vision kernels ready in {time.perf_counter() - t0:.1f} s (compiled on the first run after a change, "
          "then loaded from the cache)", flush=True)
    literal = Vision(cal, VisionParams(filter="literal"))
    label = Vision(cal, VisionParams(filter="label"))
    t_fast, st_fast, cpu_fast = time_stage(fast, images, args.repeats)
    t_label, st_label, cpu_label = time_stage(label, images, args.repeats)
    t_lit, st_lit, _ = time_stage(literal, images, 1)
    mcal = realistic_vision_calibration(cal)
    masked = Vision(mcal, realistic_vision_params())
    masked_label = Vision(mcal, realistic_vision_params(VisionParams(filter="label")))
    real = realistic_frames(args.frames)
    t_mask, st_mask, cpu_mask = time_stage(masked, real, args.repeats)
    t_mask_label, _, cpu_mask_label = time_stage(masked_label, real, args.repeats)
    t_fast2, _, _ = time_stage(fast, images, args.repeats)  # again, after: the machine's load drifts
    print(f"{len(images)} frames {cal.image_width}x{cal.image_height}, cv2 threads {cv2.getNumThreads()}")
    print("per-stage medians (ms), fast filter:   " + ", ".join(f"{s} {v * 1e3:.3f}" for s, v in st_fast.items()))
    print("per-stage medians (ms), whole-ROI labelling: " + ", ".join(f"{s} {v * 1e3:.3f}" for s, v in st_label.items()))
    print("per-stage medians (ms), literal filter: " + ", ".join(f"{s} {v * 1e3:.3f}" for s, v in st_lit.items()))
    print("per-stage medians (ms), self-mask, realistic frames: "
          + ", ".join(f"{s} {v * 1e3:.3f}" for s, v in st_mask.items()))
    print(f"self-mask: {masked.geometry.usable_count}/{masked.geometry.lines.n} lines usable; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} (1, 5, 15 min) on {os.cpu_count()} cores")
    print(f"vision_ms_median: {t_fast * 1e3:.3f} ms")
    print(f"vision_ms_median_clean_after: {t_fast2 * 1e3:.3f} ms (the clean frames again, after the self-mask's)")
    print(f"vision_ms_median_self_mask: {t_mask * 1e3:.3f} ms")
    print(f"vision_cpu_ms_median_self_mask: {cpu_mask * 1e3:.3f} ms (CPU time, process_time)")
    print(f"vision_self_mask_over_clean: {t_mask / (0.5 * (t_fast + t_fast2)):.2f} x")
    print(f"vision_cpu_ms_median: {cpu_fast * 1e3:.3f} ms (CPU time, process_time)")
    print(f"vision_label_ms_median: {t_label * 1e3:.3f} ms (CPU {cpu_label * 1e3:.3f} ms; the whole ROI labelled, clean frames)")
    print(f"vision_label_ms_median_self_mask: {t_mask_label * 1e3:.3f} ms (CPU {cpu_mask_label * 1e3:.3f} ms)")
    print(f"vision_speedup_vs_label: {t_label / t_fast:.2f} x (CPU {cpu_label / cpu_fast:.2f} x)")
    print(f"vision_speedup_vs_label_self_mask: {t_mask_label / t_mask:.2f} x (CPU {cpu_mask_label / cpu_mask:.2f} x)")
    print(f"vision_literal_bfs_ms_median: {t_lit * 1e3:.1f} ms")
    print(f"vision_speedup_vs_literal: {t_lit / t_fast:.0f} x")
    print(f"load_average_1min: {os.getloadavg()[0]:.2f} (on {os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
