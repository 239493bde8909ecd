"""Speed of the vision stage on one core: median ms per 659 x 493 frame, and the ratios against the
same stage with the noise filter run on the whole region of interest: OpenCV's labelling
(``filter="label"``, the readable form) and the literal (pure-Python queue) BFS.

Frames are rendered by the synthetic camera over random layouts and poses (clean and degraded),
and by the realistic camera preset (``omnilab.sim.camera_presets``) for the stage with a
self-mask (the calibration ``omnilab camera setup`` makes from 12 frames: mirror rod, struts and
an irregular body masked, per-line start radii, unusable lines). The load average is printed
with the figures: the machine may be shared.

Run: .venv/bin/python benchmarks/vision.py  [--frames N] [--repeats K]
``--against REV`` times only the clean and the self-mask stage, this tree's and git revision REV's
in worker processes taking turns on the same frames, and prints their ratios and whether every
scan is the same.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time

import cv2
import numpy as np
from vision_accuracy import DEGRADED, free_pose  # noqa: E402  (benchmarks/ is on sys.path when run)

from omnilab.camera.model import load_calibration
from omnilab.sim.camera_presets import (
    realistic_calibration,
    realistic_options,
    realistic_vision_calibration,
    realistic_vision_params,
)
from omnilab.sim.field import generate_layout
from omnilab.sim.render import OmniCamera, RenderOptions
from omnilab.vision.stage import STAGES, Vision, VisionParams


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


@dataclasses.dataclass
class Timing:
    median: float  # s: median over every frame of every pass
    best: float  # s: median over the frames of each frame's fastest pass (what the code costs)
    cpu: float  # s: median CPU time (time.process_time) per frame
    stages: dict[str, float]  # s: median per stage


def time_stages(cases: dict[str, tuple[Vision, list[np.ndarray]]], repeats: int) -> dict[str, Timing]:
    """Each case's time per frame over ``repeats`` passes. The passes take the cases in turn
    (every case's frames once per pass), so a slow spell of the shared machine falls on all
    of them alike; a frame's fastest pass is its cost with the least disturbance (the
    ``timeit`` convention)."""
    for vision, images in cases.values():
        for img in images[:2]:
            vision.process(img)  # warm up (tables are cached at construction already)
    wall = {k: np.zeros((repeats, len(imgs))) for k, (_, imgs) in cases.items()}
    cpu = {k: np.zeros((repeats, len(imgs))) for k, (_, imgs) in cases.items()}
    stages = {k: {s: [] for s in STAGES} for k in cases}
    for r in range(repeats):
        for k, (vision, images) in cases.items():
            for i, img in enumerate(images):
                c0 = time.process_time()
                t0 = time.perf_counter()
                res = vision.process(img)
                wall[k][r, i] = time.perf_counter() - t0
                cpu[k][r, i] = time.process_time() - c0
                for s in STAGES:
                    stages[k][s].append(res.timings[s])
    return {k: Timing(float(np.median(wall[k])), float(np.median(wall[k].min(axis=0))), float(np.median(cpu[k])),
                      {s: statistics.median(v) for s, v in stages[k].items()}) for k in cases}


def worker(path: str, repeats: int) -> dict:
    """The clean and the self-mask stage of this process's omnilab on the frames saved in ``path``:
    median ms and CPU ms a frame over ``repeats`` passes, and a digest of every scan."""
    import hashlib

    data = np.load(path)
    cal = load_calibration()
    cases = {"clean": (Vision(cal, VisionParams()), list(data["clean"])),
             "mask": (Vision(realistic_vision_calibration(cal), realistic_vision_params()), list(data["real"]))}
    t = time_stages(cases, repeats)
    digest = hashlib.sha256()
    for vision, images in cases.values():
        for img in images:
            sc = vision.process(img).scan
            for a in (sc.ranges, sc.boundary, sc.hit_px, sc.boundary_px, sc.usable):
                digest.update(np.ascontiguousarray(a).tobytes())
    return {"clean": t["clean"].median, "clean_cpu": t["clean"].cpu, "mask": t["mask"].median,
            "mask_cpu": t["mask"].cpu, "digest": digest.hexdigest()}


def against(rev: str, n_frames: int, repeats: int, rounds: int) -> None:
    """This tree's vision stage against git revision ``rev``'s on the same frames (rendered here),
    in worker processes taking turns, ``rounds`` rounds (``rev``'s ``omnilab/`` extracted once)."""
    import json
    import subprocess
    import sys
    import tempfile

    from revision import HERE as here
    from revision import tree_of

    old_root = tree_of(rev)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "frames.npz")
        np.savez(path, clean=np.stack(frames(n_frames)), real=np.stack(realistic_frames(n_frames)))
        rows: dict[str, list[dict]] = {"old": [], "new": []}
        for k in range(rounds):
            for name in (("old", "new") if k % 2 == 0 else ("new", "old")):
                env = dict(os.environ, PYTHONPATH=old_root if name == "old" else here)
                out = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", path, str(repeats)],
                                     capture_output=True, text=True, check=True, env=env,
                                     cwd=old_root if name == "old" else here).stdout
                rows[name].append(json.loads(out.strip().splitlines()[-1]))
    same = {r["digest"] for r in rows["old"] + rows["new"]}
    print(f"# against {rev}: {n_frames} frames each, {repeats} passes, {rounds} rounds taking turns; every scan the "
          f"same: {len(same) == 1}; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for case in ("clean", "mask"):
        o = statistics.median(r[case] for r in rows["old"])
        n = statistics.median(r[case] for r in rows["new"])
        oc = statistics.median(r[case + "_cpu"] for r in rows["old"])
        nc = statistics.median(r[case + "_cpu"] for r in rows["new"])
        name = "vision" if case == "clean" else "vision_self_mask"
        print(f"{name}_ms_median_{rev}: {o * 1e3:.3f} ms (CPU {oc * 1e3:.3f} ms)")
        print(f"{name}_ms_median_this: {n * 1e3:.3f} ms (CPU {nc * 1e3:.3f} ms)")
        print(f"{name}_speedup_vs_{rev}: {o / n:.2f} x (CPU {oc / nc:.2f} x)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=25)
    ap.add_argument("--against", metavar="REV", help="only: the clean and self-mask stages against git revision REV's")
    ap.add_argument("--rounds", type=int, default=4, help="--against: rounds of the two taking turns")
    ap.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)  # frames file, repeats
    args = ap.parse_args()
    cv2.setNumThreads(1)  # one core
    if args.worker:
        import json

        print(json.dumps(worker(args.worker[0], int(args.worker[1]))))
        return
    if args.against:
        against(args.against, args.frames, args.repeats, args.rounds)
        return
    cal = load_calibration()
    images = frames(args.frames)
    fast = Vision(cal, VisionParams())
    t0 = time.perf_counter()
    fast.process(images[0])  # the compiled line search: compiled now, or loaded from numba's cache
    print(f"vision kernels ready in {time.perf_counter() - t0:.1f} s (compiled on the first run after a change, "
          "then loaded from the cache)", flush=True)
    literal = Vision(cal, VisionParams(filter="literal"))
    label = Vision(cal, VisionParams(filter="label"))
    mcal = realistic_vision_calibration(cal)
    masked = Vision(mcal, realistic_vision_params())
    masked_label = Vision(mcal, realistic_vision_params(VisionParams(filter="label")))
    masked_levels = Vision(mcal, realistic_vision_params().replace(exposure="levels"))  # the black level between body and floor
    real = realistic_frames(args.frames)
    t = time_stages({"fast": (fast, images), "label": (label, images), "mask": (masked, real),
                     "mask_label": (masked_label, real), "mask_levels": (masked_levels, real)}, args.repeats)
    lit = time_stages({"literal": (literal, images)}, 1)["literal"]
    fast_t, label_t, mask_t, mask_label_t = t["fast"], t["label"], t["mask"], t["mask_label"]
    print(f"{len(images)} frames {cal.image_width}x{cal.image_height}, cv2 threads {cv2.getNumThreads()}, "
          f"{args.repeats} passes")
    for name, tm in (("fast filter", fast_t), ("whole-ROI labelling", label_t), ("literal filter", lit),
                     ("self-mask, realistic frames", mask_t)):
        print(f"per-stage medians (ms), {name}: " + ", ".join(f"{s} {v * 1e3:.3f}" for s, v in tm.stages.items()))
    print(f"self-mask: {masked.geometry.usable_count}/{masked.geometry.lines.n} lines usable; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} (1, 5, 15 min) on {os.cpu_count()} cores")
    print("(median: over every frame of every pass; best: the median over the frames of each frame's "
          "fastest pass; cpu: process time)")
    print(f"vision_ms_median: {fast_t.median * 1e3:.3f} ms")
    print(f"vision_ms_best: {fast_t.best * 1e3:.3f} ms")
    print(f"vision_cpu_ms_median: {fast_t.cpu * 1e3:.3f} ms")
    print(f"vision_ms_median_self_mask: {mask_t.median * 1e3:.3f} ms")
    print(f"vision_ms_best_self_mask: {mask_t.best * 1e3:.3f} ms")
    print(f"vision_cpu_ms_median_self_mask: {mask_t.cpu * 1e3:.3f} ms")
    print(f"vision_self_mask_over_clean: {mask_t.median / fast_t.median:.2f} x")
    print(f"vision_ms_median_self_mask_levels: {t['mask_levels'].median * 1e3:.3f} ms (exposure levels)")
    print(f"vision_self_mask_levels_over_floor: {t['mask_levels'].median / mask_t.median:.2f} x")
    print(f"vision_label_ms_median: {label_t.median * 1e3:.3f} ms (CPU {label_t.cpu * 1e3:.3f} ms; the whole ROI "
          "labelled, clean frames)")
    print(f"vision_label_ms_median_self_mask: {mask_label_t.median * 1e3:.3f} ms (CPU {mask_label_t.cpu * 1e3:.3f} ms)")
    print(f"vision_speedup_vs_label: {label_t.median / fast_t.median:.2f} x (CPU {label_t.cpu / fast_t.cpu:.2f} x)")
    print(f"vision_speedup_vs_label_self_mask: {mask_label_t.median / mask_t.median:.2f} x "
          f"(CPU {mask_label_t.cpu / mask_t.cpu:.2f} x)")
    print(f"vision_literal_bfs_ms_median: {lit.median * 1e3:.1f} ms")
    print(f"vision_speedup_vs_literal: {lit.median / fast_t.median:.0f} x")
    print(f"load_average_1min: {os.getloadavg()[0]:.2f} (on {os.cpu_count()} cores)")

if __name__ == "__main__":
    main()
