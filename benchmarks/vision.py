"""Speed of the vision stage on one core: median ms per 659 x 493 frame, and the ratios against the
same stage with the noise filter run on the whole region of interest: OpenCV's labelling
(``filter="label"``, the readable form) and the literal (pure-Python queue) BFS.

Frames are rendered by the synthetic camera over random layouts and poses (clean and degraded),
and by the realistic camera preset (``omnilab.sim.camera_presets``) for the stage with a
self-mask (the calibration ``omnilab camera setup`` makes from 12 frames: mirror rod, struts and
an irregular body masked, per-line start radii, unusable lines). The load average is printed
with the figures: the machine may be shared.

Run: .venv/bin/python benchmarks/vision.py  [--frames N] [--repeats K]
``--against REV`` times only the clean and the self-mask stage, this tree's and git revision REV's,
one worker process each, pass by pass in turn on the same frames (``--repeats`` passes), and
prints their ratios and whether every scan is the same.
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


def serve(path: str) -> None:
    """Worker: the clean and the self-mask stage of this process's omnilab on the frames saved in
    ``path``; for each case named on stdin (one a line) one pass over its frames, written as a JSON
    line: each frame's wall and CPU time (s) and a digest of every scan."""
    import hashlib
    import json
    import sys

    data = np.load(path)
    cal = load_calibration()
    cases = {"clean": (Vision(cal, VisionParams()), list(data["clean"])),
             "mask": (Vision(realistic_vision_calibration(cal), realistic_vision_params()), list(data["real"]))}
    for vision, images in cases.values():
        for img in images[:2]:
            vision.process(img)  # warm up
    print("ready", flush=True)
    for line in sys.stdin:
        vision, images = cases[line.strip()]
        wall, cpu, digest = [], [], hashlib.sha256()
        for img in images:
            c0, t0 = time.process_time(), time.perf_counter()
            sc = vision.process(img).scan
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            for a in (sc.ranges, sc.boundary, sc.hit_px, sc.boundary_px, sc.usable):
                digest.update(np.ascontiguousarray(a).tobytes())
        print(json.dumps({"wall": wall, "cpu": cpu, "digest": digest.hexdigest()}), flush=True)


def against(rev: str, n_frames: int, repeats: int) -> None:
    """This tree's clean and self-mask vision stages against git revision ``rev``'s
    (:func:`revision.tree_of`) on the same frames (rendered here), one worker process each, pass by
    pass in turn (the order swapped every pass), ``repeats`` passes a case: the ratio of their median
    times a frame, and whether every scan is the same."""
    import json
    import subprocess
    import sys
    import tempfile

    from revision import HERE, tree_of

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "frames.npz")
        np.savez(path, clean=np.stack(frames(n_frames)), real=np.stack(realistic_frames(n_frames)))
        workers = {name: subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker", path],
                                          stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=root,
                                          env=dict(os.environ, PYTHONPATH=root))
                   for name, root in (("old", tree_of(rev)), ("new", HERE))}
        rows = {(name, case): [] for name in workers for case in ("clean", "mask")}
        try:
            for w in workers.values():
                assert w.stdout.readline().strip() == "ready"
            for k in range(repeats):
                for case in ("clean", "mask"):
                    for name in (("old", "new") if k % 2 == 0 else ("new", "old")):
                        workers[name].stdin.write(case + "\n")
                        workers[name].stdin.flush()
                        rows[name, case].append(json.loads(workers[name].stdout.readline()))
        finally:
            for w in workers.values():
                w.stdin.close()
                w.wait()
    same = all(len({r["digest"] for r in rows["old", c] + rows["new", c]}) == 1 for c in ("clean", "mask"))
    print(f"# against {rev}: {n_frames} frames each, {repeats} passes in turn; every scan the same: {same}; load "
          f"average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for case in ("clean", "mask"):
        med = {(name, kind): float(np.median([t for r in rows[name, case] for t in r[kind]]))
               for name in workers for kind in ("wall", "cpu")}
        name = "vision" if case == "clean" else "vision_self_mask"
        print(f"{name}_ms_median_{rev}: {med['old', 'wall'] * 1e3:.3f} ms (CPU {med['old', 'cpu'] * 1e3:.3f} ms)")
        print(f"{name}_ms_median_this: {med['new', 'wall'] * 1e3:.3f} ms (CPU {med['new', 'cpu'] * 1e3:.3f} ms)")
        print(f"{name}_speedup_vs_{rev}: {med['old', 'wall'] / med['new', 'wall']:.2f} x "
              f"(CPU {med['old', 'cpu'] / med['new', 'cpu']:.2f} x)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=25)
    ap.add_argument("--against", metavar="REV", help="only: the clean and self-mask stages against git revision REV's")
    ap.add_argument("--worker", help=argparse.SUPPRESS)  # frames file: serve
    args = ap.parse_args()
    cv2.setNumThreads(1)  # one core
    if args.worker:
        serve(args.worker)
        return
    if args.against:
        against(args.against, args.frames, args.repeats)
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
