"""Speed of the synthetic omni camera (omnilab.sim.render) on one core.

Renders frames of 8-obstacle challenge layouts from random poses and prints the median time per
frame, without and with the noise options, and the speed-up against two straightforward
reference renderers kept here:

- a naive vectorised per-pixel 3-D ray tracer: every annulus pixel's viewing ray (precomputed
  once, as the renderer does) against every box by a 3-D slab test and the floor plane, then a
  texture look-up of the floor point (numpy, whole frame at once);
- a per-pixel Python loop doing the same, timed on a random subsample of pixels and scaled to
  the full annulus (a full frame would take minutes).

Times are medians over frames of the best of 3 runs per frame, wall clock and the thread's CPU
time (the machine is shared: the CPU time is the one-core cost, the wall time what a caller
waited). Run: ``.venv/bin/python benchmarks/render.py`` (``--quick`` for fewer frames).
``--against REV`` also renders the same frames with the renderer of git revision REV (its
``omnilab/sim/render.py``, loaded beside this one), the two taking turns frame by frame, and
prints the ratio of their CPU times and whether every image and label is the same: for the clean
camera, the noisy one and the realistic one (``omnilab.sim.camera_presets``).
Headline figures are printed last, one a line.
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from omnilab.camera.model import load_calibration  # noqa: E402
from omnilab.geometry import Pose2, points_in_polygons  # noqa: E402
from omnilab.sim.field import generate_layout  # noqa: E402
from omnilab.sim.render import (  # noqa: E402
    BOX_CLASS_BASE,
    M_BACKGROUND,
    M_FLOOR,
    M_OFF_CARPET,
    OmniCamera,
    RenderOptions,
    camera_geometry,
    material_tables,
    scene_boxes,
)


def random_poses(layout, n, rng):
    """``n`` poses on the carpet between the goals, robot centre outside every footprint."""
    out = []
    corners = layout.corners()
    while len(out) < n:
        p = Pose2(rng.uniform(-2.3, 2.3), rng.uniform(-1.3, 1.3), rng.uniform(-np.pi, np.pi))
        if not points_in_polygons(p.xy[None], corners)[0].any():
            out.append(p)
    return out


class NaiveRenderer:
    """Reference: per-pixel 3-D ray-box slab test against every box, vectorised over pixels."""

    def __init__(self, cam: OmniCamera):
        geo = cam.geometry
        cal = cam.cal
        self.cam = cam
        self.flat = np.sort(geo.flat_index)
        h, w = cal.shape
        uv = np.column_stack([self.flat % w, self.flat // w]).astype(float)
        self.rays = cal.pixel_to_ray(uv)  # static in the robot frame
        self.base = geo.base_codes
        self.boxes = scene_boxes(cam.layout)
        self.shape = cal.shape
        self.height = cal.focus_height
        self.colours, self.labels = material_tables()

    def codes(self, pose: Pose2) -> np.ndarray:
        c, s = np.cos(pose.theta), np.sin(pose.theta)
        r = self.rays
        d = np.column_stack([c * r[:, 0] - s * r[:, 1], s * r[:, 0] + c * r[:, 1], r[:, 2]])
        o = np.array([pose.x, pose.y, self.height])
        with np.errstate(divide="ignore", invalid="ignore"):
            best = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.inf)
        code = np.where(np.isfinite(best), M_FLOOR, M_BACKGROUND).astype(np.uint8)
        b = self.boxes
        for i in range(b.centers.shape[0]):
            cy, sy = np.cos(b.yaw[i]), np.sin(b.yaw[i])
            rel = o[:2] - b.centers[i]
            oo = np.array([cy * rel[0] + sy * rel[1], -sy * rel[0] + cy * rel[1], o[2]])
            dd = np.column_stack([cy * d[:, 0] + sy * d[:, 1], -sy * d[:, 0] + cy * d[:, 1], d[:, 2]])
            lo = np.array([-b.half[i, 0], -b.half[i, 1], 0.0])
            hi = np.array([b.half[i, 0], b.half[i, 1], b.height[i]])
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (lo - oo) / dd, (hi - oo) / dd
            t_near = np.nanmax(np.fmin(t1, t2), axis=1)
            t_far = np.nanmin(np.fmax(t1, t2), axis=1)
            hit = (t_near <= t_far) & (t_far > 0) & (t_near < best)
            best = np.where(hit, t_near, best)
            code = np.where(hit, BOX_CLASS_BASE[b.kind[i]], code)
        tex = self.cam.texture
        floor = code == M_FLOOR
        p = o[:2] + d[floor, :2] * best[floor, None]
        j = np.rint((p[:, 0] - tex.x0) / tex.resolution).astype(np.int64)
        i = np.rint((p[:, 1] - tex.y0) / tex.resolution).astype(np.int64)
        ok = (i >= 0) & (i < tex.codes.shape[0]) & (j >= 0) & (j < tex.codes.shape[1])
        fc = np.full(p.shape[0], M_OFF_CARPET, dtype=np.uint8)
        fc[ok] = tex.codes[i[ok], j[ok]]
        code[floor] = fc
        out = self.base.copy()
        out.reshape(-1)[self.flat] = code
        return out

    def render(self, pose: Pose2) -> np.ndarray:
        codes = self.codes(pose)
        return cv2.applyColorMap(codes, self.colours), cv2.LUT(codes, self.labels)


def python_loop_pixel(rays, boxes, pose, height):
    """Per-pixel Python loop (reference of the reference): what one pixel's ray hits first."""
    c, s = np.cos(pose.theta), np.sin(pose.theta)
    out = []
    for rx, ry, rz in rays.tolist():
        dx, dy, dz = c * rx - s * ry, s * rx + c * ry, rz
        best = -height / dz if dz < 0 else float("inf")
        what = 1 if dz < 0 else 0
        for k in range(boxes.centers.shape[0]):
            cx, cy = boxes.centers[k]
            cyw, syw = np.cos(boxes.yaw[k]), np.sin(boxes.yaw[k])
            ox, oy = pose.x - cx, pose.y - cy
            lo_t, hi_t = -float("inf"), float("inf")
            for o_, d_, half in ((cyw * ox + syw * oy, cyw * dx + syw * dy, boxes.half[k, 0]),
                                 (-syw * ox + cyw * oy, -syw * dx + cyw * dy, boxes.half[k, 1]),
                                 (height - boxes.height[k] / 2, dz, boxes.height[k] / 2)):
                if abs(d_) < 1e-15:
                    if abs(o_) > half:
                        lo_t, hi_t = 1.0, 0.0
                    continue
                t1, t2 = (-half - o_) / d_, (half - o_) / d_
                lo_t, hi_t = max(lo_t, min(t1, t2)), min(hi_t, max(t1, t2))
            if lo_t <= hi_t and hi_t > 0 and lo_t < best:
                best, what = lo_t, 4
        out.append(what)
    return out


def median_ms(fn, poses, repeat=3):
    """Median over poses of the best of ``repeat`` runs: (wall-clock ms, this thread's CPU ms).

    The best of a few runs drops the time the shared machine spends on other processes; the
    CPU time (``time.thread_time``) is the single-core cost itself."""
    wall, cpu = [], []
    for p in poses:
        w, c = [], []
        for _ in range(repeat):
            t, tc = time.perf_counter(), time.thread_time()
            fn(p)
            c.append(time.thread_time() - tc)
            w.append(time.perf_counter() - t)
        wall.append(min(w))
        cpu.append(min(c))
    return 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu))


def renderer_of(rev: str):
    """The module omnilab/sim/render.py of git revision ``rev``, loaded under its own name."""
    import importlib.util
    import subprocess
    import tempfile

    src = subprocess.run(["git", "show", f"{rev}:omnilab/sim/render.py"], capture_output=True, text=True,
                         check=True, cwd=os.path.dirname(os.path.abspath(__file__))).stdout
    path = os.path.join(tempfile.mkdtemp(prefix="render_rev_"), "render_rev.py")
    with open(path, "w") as f:
        f.write(src)
    spec = importlib.util.spec_from_file_location("render_rev", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["render_rev"] = mod
    spec.loader.exec_module(mod)
    return mod


def against(rev: str, cal, layouts, poses, options: RenderOptions | None = None
            ) -> tuple[float, float, float, bool]:
    """(this renderer's median CPU ms a frame, REV's, their ratio REV / this, every frame the same),
    both cameras with ``options`` (given to REV's as its own RenderOptions)."""
    import dataclasses

    old = renderer_of(rev)
    options = options or RenderOptions()
    old_options = old.RenderOptions(**dataclasses.asdict(options))
    pairs = [(OmniCamera(cal, lay, options), old.OmniCamera(cal, lay, old_options)) for lay in layouts]
    same, new_t, old_t = True, [], []
    for (cam, ref), ps in zip(pairs, poses):
        cam.render(ps[0]), ref.render(ps[0])
        for i, p in enumerate(ps):
            t = {}
            for name, c in (("new", cam), ("old", ref)) if i % 2 else (("old", ref), ("new", cam)):
                best = np.inf
                for _ in range(3):
                    t0 = time.thread_time()
                    f = c.render(p, time=0.1 * i)
                    best = min(best, time.thread_time() - t0)
                t[name] = (best, f)
            new_t.append(t["new"][0])
            old_t.append(t["old"][0])
            same &= bool(np.array_equal(t["new"][1].image, t["old"][1].image)
                         and np.array_equal(t["new"][1].labels, t["old"][1].labels))
    n, o = float(np.median(new_t)), float(np.median(old_t))
    return 1e3 * n, 1e3 * o, o / n, same


def main() -> None:
    cv2.setNumThreads(1)
    load = os.getloadavg()
    quick = "--quick" in sys.argv
    rev = sys.argv[sys.argv.index("--against") + 1] if "--against" in sys.argv else None
    n_frames = 40 if quick else 200
    cal = load_calibration()
    rng = np.random.default_rng(0)
    layouts = [generate_layout(s) for s in range(5)]
    cams = [OmniCamera(cal, lay) for lay in layouts]
    noisy = [OmniCamera(cal, lay, RenderOptions(noise_std=4.0, blur_sigma=0.8, lighting=0.3, seed=1))
             for lay in layouts]
    poses = [random_poses(lay, n_frames // len(layouts), rng) for lay in layouts]
    for cam, ps in zip(cams, poses):  # warm-up (geometry cache, allocations)
        cam.render(ps[0])

    t_geo = time.perf_counter()
    camera_geometry.cache_clear()
    camera_geometry(cal)
    geo_ms = 1e3 * (time.perf_counter() - t_geo)

    fast = np.array([median_ms(cam.render, ps) for cam, ps in zip(cams, poses)])
    fast_ms, fast_cpu = np.median(fast, axis=0)
    noise = np.array([median_ms(cam.render, ps[:10]) for cam, ps in zip(noisy, poses)])
    noise_ms, noise_cpu = np.median(noise, axis=0)

    # Naive vectorised reference, same frames (fewer: it is slow), and agreement of its labels.
    ref_ms, agree = [], []
    for cam, ps in zip(cams, poses):
        naive = NaiveRenderer(cam)
        sub = ps[:3]
        ref_ms.append(median_ms(naive.render, sub, repeat=1)[0])
        for p in sub:
            a = cam.render(p).labels
            b = naive.render(p)[1]
            agree.append(np.mean(a == b))
    ref_ms_med = float(np.median(ref_ms))

    # Per-pixel Python loop on a subsample, scaled to the annulus.
    geo = camera_geometry(cal)
    n_pix = geo.flat_index.shape[0]
    sub_idx = rng.choice(n_pix, 1500, replace=False)
    flat = geo.flat_index[sub_idx]
    uv = np.column_stack([flat % cal.image_width, flat // cal.image_width]).astype(float)
    rays = cal.pixel_to_ray(uv)
    boxes = scene_boxes(layouts[0])
    t = time.perf_counter()
    python_loop_pixel(rays, boxes, poses[0][0], cal.focus_height)
    loop_ms = 1e3 * (time.perf_counter() - t) * n_pix / len(sub_idx)

    vs = against(rev, cal, layouts, poses) if rev else None
    if rev:  # the noisy camera and the realistic one (its body, mount, lens, scene, motion blur, JPEG)
        from omnilab.sim.camera_presets import realistic_calibration, realistic_options

        vs_noisy = against(rev, cal, layouts, [ps[:10] for ps in poses], noisy[0].options)
        vs_real = against(rev, realistic_calibration(cal), layouts, [ps[:10] for ps in poses], realistic_options(seed=2))
    print(f"load average at start: {load[0]:.2f} (2 cores shared with other jobs)")
    print(f"frames timed: {sum(len(p) for p in poses)} over {len(layouts)} layouts of "
          f"{layouts[0].n} obstacles (+6 goal walls), {n_pix} annulus pixels, one core")
    print(f"per-calibration precompute: {geo_ms:.0f} ms (once)")
    print(f"reference (vectorised per-pixel 3-D ray-box) labels agree on "
          f"{100 * np.median(agree):.2f} % of pixels (median over {len(agree)} frames)")
    print(f"per-pixel Python loop timed on {len(sub_idx)} pixels and scaled to {n_pix}")
    print(f"render_ms_median: {fast_ms:.2f} ms")
    print(f"render_fps: {1e3 / fast_ms:.0f} fps")
    print(f"render_cpu_ms_median: {fast_cpu:.2f} ms")
    print(f"render_noisy_ms_median: {noise_ms:.2f} ms")
    print(f"render_noisy_cpu_ms_median: {noise_cpu:.2f} ms")
    print(f"render_noisy_fps: {1e3 / noise_ms:.0f} fps")
    print(f"reference_vectorised_ms_median: {ref_ms_med:.1f} ms")
    print(f"speedup_vs_vectorised_reference: {ref_ms_med / fast_ms:.1f} x")
    print(f"reference_python_loop_ms_estimate: {loop_ms:.0f} ms")
    print(f"speedup_vs_python_loop_reference: {loop_ms / fast_ms:.0f} x")
    if vs is not None:
        print(f"# against {rev}, frame by frame in turn: every image and label the same: {vs[3]}; load average "
              f"now {os.getloadavg()[0]:.2f}")
        print(f"render_cpu_ms_median_{rev}: {vs[1]:.2f} ms")
        print(f"render_cpu_ms_median_this: {vs[0]:.2f} ms")
        print(f"render_speedup_vs_{rev}: {vs[2]:.2f} x")
        for name, v in (("noisy", vs_noisy), ("realistic", vs_real)):
            print(f"# {name} camera against {rev}: every image and label the same: {v[3]}")
            print(f"render_{name}_speedup_vs_{rev}: {v[2]:.2f} x ({v[1]:.2f} ms / {v[0]:.2f} ms CPU)")


if __name__ == "__main__":
    main()
