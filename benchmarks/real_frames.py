"""Real frames of a robot we did not build: what camera set-up and the vision stage make of them.

The frames are in data/real (see its PROVENANCE.md and LABELS.md): Team Omicron's RoboCup Junior
robot, 8 snapshots from its own omni camera (one mount; program versions v4.6b and v5.5b), and
4 photos of the same kind of camera held by hand over a model field (another mount and size).
The body and floor masks were drawn by hand.

Everything runs the product's own path: ``omnilab camera setup FRAMES --calibration CAL --out
NEW`` (the command itself, in-process, its printout kept), then the vision stage
(``omnilab.vision.stage.Vision``) with NEW on the frames. So it measures whatever setup and
vision do on the branch it runs on. CAL is ``calibration_team_model.json`` (the team's own
radius-to-distance polynomial as the distance model) or ``calibration_hyperbola.json`` (our
datasheet mirror scaled to the frame: what a new user would start from).

Figures (``name: value unit``):

- setup on all 8 robot frames: its exit status, the WARNING lines it printed, the inner radius
  it chose; the self-mask's coverage of the hand-drawn body (% of body pixels in the
  calibration's robot pixels: the self-mask, or without one the inner disc) and the share of the
  hand-drawn floor region it covers (%: wrongly masked); the same for the mask grown by the vision
  stage's ``mask_margin_px`` (the pixels the stage leaves out);
- the same masks from the 4 v4.6b frames and from the 4 v5.5b frames: their IoU (stability), and
  each one's coverage and floor share: the cues were tuned on frames 5-8 (v4.6b), so frames 9-12
  (v5.5b) are the held-out figure (but for the rays cue's never-floor rule, which has no number of
  its own and was found on the leave-one-out sets below, frames 9-12 among them);
- cross-validation, so that the figure does not rest on one split: setup on 4 frames two of each
  session (5,6,9,10 / 7,8,11,12 / 5,7,9,11 / 6,8,10,12) and on the 8 leave-one-out sets of 7; each
  split's coverage and floor share (saved mask, and grown by ``mask_margin_px``), each a line of its
  own, for these 12 splits and the held-out frames 9-12; then the worst of those 13 (least coverage,
  largest floor share, and which split) and how many meet the issue's 95 % / 2 %; the body's edge scatter: how far the body's edge
  found along a ray in one view lies from its median over the views (median over the rays where all
  views agree within 10 px), the uncertainty ``mask_margin_px`` has to cover (``--no-cross-validation``
  skips the splits; ``--draw DIR`` writes each split's misses, red, and wrongly masked floor, blue,
  over the median of its frames);
- on the 8 frames with the new calibration: frames usable, scan lines ending within 0.40 m of
  the centre (% of all lines), lines stopping on the labelled ball (and lines that cross it),
  lines stopping on white pixels (S < 60, V > 170 at the hit pixel: field lines, by colour);
- lighting: the share of lines whose range changes by more than 10 cm (inf <-> finite counts)
  under brightness x0.6 / x1.4 and gamma 0.7 / 1.5 (V' = 255 (V / 255)^gamma), and the frames
  that become unusable;
- mixed sessions: setup on the 4 v4.6b frames plus the 4 v5.5b frames shifted by (24, 18) px (as
  if the mirror had moved between sessions): how many of the shifted frames setup names;
  setup on robot and bench frames together (two image sizes): its exit status;
- the bench photos: setup's exit status (refused: the rim fit fails on them), its coverage and floor
  share there (forced), and the same with the rim judged by hand kept (``--keep-rim``), and whether
  setup then warns of the hand holding the camera;
- distance models: where 1 m and 4 m land (px) under the team's polynomial and under the
  datasheet hyperbola scaled to the frame, and the distance each gives at the floor region's
  edge (280 px: the carpet visibly goes on to there).

If setup refuses the frames (exit status 1 and its reason, both printed) and has a ``--force``
option, it is run again with it, so that the figures after it still say what the forced mask
does (marked "forced"). ``--start hyperbola`` starts from the scaled datasheet calibration.

Run: .venv/bin/python benchmarks/real_frames.py [--start team|hyperbola] [--no-cross-validation] [--draw DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from omnilab.camera.model import Calibration
from omnilab.camera.selfmask import iou, learn_floor, ray_body
from omnilab.cli import main as omnilab_main
from omnilab.vision.stage import Vision, VisionParams

DATA = Path(__file__).resolve().parent.parent / "data" / "real"
ROBOT, BENCH = DATA / "omicron_robot", DATA / "omicron_bench"
NEAR_M = 0.40  # m, "ending within 0.40 m of the centre"
CHANGE_M = 0.10  # m, a range change that counts under a lighting change
LIGHTING = (("brightness_x0.6", "gain", 0.6), ("brightness_x1.4", "gain", 1.4),
            ("gamma_0.7", "gamma", 0.7), ("gamma_1.5", "gamma", 1.5))
SHIFT = (24, 18)  # px, the moved mirror of the mixed-session case


def labels(folder: Path) -> dict:
    return json.loads((folder / "labels.json").read_text())


def mask_png(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise SystemExit(f"cannot read {path}")
    return img > 127


def relit(img: np.ndarray, kind: str, k: float) -> np.ndarray:
    x = img.astype(np.float32)
    out = x * k if kind == "gain" else 255.0 * (x / 255.0) ** k
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def shifted(img: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """The frame moved by (dx, dy) px, the uncovered border black (the outside of the mirror)."""
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(img, m, (img.shape[1], img.shape[0]), flags=cv2.INTER_NEAREST, borderValue=(0, 0, 0))


def run_setup(paths: list[Path], cal: Path, out: Path, *extra: str) -> tuple[int, str, Calibration | None]:
    """``omnilab camera setup`` in-process: (exit status, what it printed, the new calibration)."""
    buf = io.StringIO()
    argv = ["camera", "setup", *map(str, paths), "--calibration", str(cal), "--out", str(out), *extra]
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        try:
            code = omnilab_main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
            if not isinstance(exc.code, int):
                print(exc.code)
    return int(code or 0), buf.getvalue(), (Calibration.load(out) if code in (0, None) and out.is_file() else None)


def setup_has_force() -> bool:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.suppress(SystemExit):
        omnilab_main(["camera", "setup", "--help"])
    return "--force" in buf.getvalue()


def warnings_in(text: str) -> list[str]:
    return [ln.strip() for ln in text.splitlines() if "warn" in ln.lower() or "refus" in ln.lower()]


def mask_figures(cal: Calibration, body: np.ndarray, floor: np.ndarray) -> tuple[float, float]:
    robot = cal.robot_pixels()
    return 100.0 * (robot & body).sum() / body.sum(), 100.0 * (robot & floor).sum() / floor.sum()


def cross_validation_splits(names: list[str]) -> dict[str, list[str]]:
    """The splits beside the two sessions: 4 frames, two of each session, and leave-one-out (7 of 8)."""
    def num(n: str) -> str:
        return n.split("_")[0].removeprefix("frame").removesuffix(".jpg")

    out = {}
    for idx in ((0, 1, 4, 5), (2, 3, 6, 7), (0, 2, 4, 6), (1, 3, 5, 7)):
        out["frames_" + ",".join(num(names[i]) for i in idx)] = [names[i] for i in idx]
    for n in names:
        out[f"all_but_{num(n)}"] = [m for m in names if m != n]
    return out


def edge_scatter_px(images: list[np.ndarray], cal: Calibration) -> float:
    """px: median over the rays where all views agree within 10 px of how far the body's edge found in one
    view (the rays cue's end, :func:`omnilab.camera.selfmask.ray_body`) lies from its median over the views."""
    v, u = np.mgrid[0 : cal.shape[0], 0 : cal.shape[1]]
    disc = np.hypot(u - cal.cx, v - cal.cy) <= cal.outer_radius_px
    views = np.stack(images)
    floor = learn_floor(views, disc)
    if floor is None:
        return float("nan")
    _, ends = ray_body(views, cal.cx, cal.cy, cal.outer_radius_px, floor)
    dev = np.abs(ends - np.median(ends, axis=0))
    agree = (dev <= 10.0).all(axis=0)
    return float(np.median(dev[:, agree])) if agree.any() else float("nan")


def draw_misses(path: Path, images: list[np.ndarray], mask: np.ndarray, body: np.ndarray, floor: np.ndarray) -> None:
    """The median of ``images`` with the body's pixels the mask misses red, the floor it masks blue, the
    hand-drawn body's outline yellow and the mask's white."""
    out = np.median(np.stack(images), axis=0).astype(np.uint8)
    out[body & ~mask] = (0, 0, 255)
    out[floor & mask] = (255, 0, 0)
    for m, colour in ((body, (0, 255, 255)), (mask, (255, 255, 255))):
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, colour, 1)
    cv2.imwrite(str(path), out)


def crosses_ball(res, ball: tuple[float, float, float]) -> tuple[int, int]:
    """(lines stopping on the ball, lines whose usable path crosses it)."""
    u, v, r = ball
    lines = res.geometry.lines
    pts = lines.entry_px  # (N, S, 2)
    on = np.hypot(pts[..., 0] - u, pts[..., 1] - v) <= r
    crosses = (on & res.geometry.line_free).any(axis=1)
    hit = res.scan.hit_px
    stop = np.isfinite(hit[:, 0]) & (np.hypot(hit[:, 0] - u, hit[:, 1] - v) <= r + 2.0)
    return int(stop.sum()), int(crosses.sum())


def stops_on_white(res, img: np.ndarray) -> int:
    hit = res.scan.hit_px
    ok = np.isfinite(hit[:, 0])
    if not ok.any():
        return 0
    u = np.clip(np.rint(hit[ok, 0]).astype(int), 0, img.shape[1] - 1)
    v = np.clip(np.rint(hit[ok, 1]).astype(int), 0, img.shape[0] - 1)
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)[v, u]
    return int(((hsv[:, 1] < 60) & (hsv[:, 2] > 170)).sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--start", choices=("team", "hyperbola"), default="team",
                    help="the calibration setup starts from (default %(default)s)")
    ap.add_argument("--no-cross-validation", action="store_true", help="skip the cross-validation splits")
    ap.add_argument("--draw", type=Path, metavar="DIR", help="write each split's misses over its frames to DIR")
    args = ap.parse_args()
    if args.draw is not None:
        args.draw.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} (1, 5, 15 min) on {os.cpu_count()} cores")
    lab = labels(ROBOT)
    names = lab["frames"]
    paths = [ROBOT / n for n in names]
    missing = [p.name for p in paths if not p.exists()]
    if missing:  # the frames are not committed: PROVENANCE.md says where each comes from
        raise SystemExit(f"real_frames: {len(missing)} frames are not in {ROBOT.relative_to(DATA.parent.parent)}/ "
                         f"({', '.join(missing[:3])}, ...): put them there from the sources "
                         "data/real/PROVENANCE.md names")
    images = [cv2.imread(str(p)) for p in paths]
    body, floor = mask_png(ROBOT / "body_mask.png"), mask_png(ROBOT / "floor_mask.png")
    team_cal = ROBOT / "calibration_team_model.json"
    hyp_cal = ROBOT / "calibration_hyperbola.json"
    start = team_cal if args.start == "team" else hyp_cal
    print(f"setup starts from {start.relative_to(DATA.parent.parent)}")
    sess_a, sess_b = lab["sessions"]["v4.6b"], lab["sessions"]["v5.5b"]
    fig: dict[str, str] = {}

    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        # -- setup on all 8 frames, and on each session alone
        t0 = time.perf_counter()
        code, text, new = run_setup(paths, start, tmp / "all.json")
        t_setup = time.perf_counter() - t0
        print("setup on the 8 robot frames:\n  " + "\n  ".join(text.strip().splitlines()))
        fig["setup_exit_status"] = f"{code}"
        fig["setup_warnings"] = f"{len(warnings_in(text))} lines"
        fig["setup_seconds"] = f"{t_setup:.2f} s"
        force = () if code == 0 or not setup_has_force() else ("--force",)
        if force:
            code, text, new = run_setup(paths, start, tmp / "all.json", *force)
            print("forced:\n  " + "\n  ".join(text.strip().splitlines()))
            fig["setup_forced"] = f"yes (exit {code})"
        if new is None:
            raise SystemExit("setup failed on the robot frames: nothing further to measure")
        fig["setup_inner_radius"] = f"{new.inner_radius_px:.1f} px"
        fig["setup_centre_offset_from_body"] = (
            f"{np.hypot(new.cx - lab['body_centre_px'][0], new.cy - lab['body_centre_px'][1]):.1f} px")
        cov, flo = mask_figures(new, body, floor)
        fig["selfmask_body_coverage"] = f"{cov:.1f} %"
        fig["selfmask_floor_masked"] = f"{flo:.2f} %"
        fig["selfmask_image_share"] = f"{100 * new.robot_pixels().mean():.2f} %"
        margin = VisionParams().mask_margin_px  # what the vision stage leaves out: the mask grown by its margin
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1, 2 * margin + 1))

        def grown_figures(c: Calibration) -> tuple[float, float]:
            grown = cv2.dilate(c.robot_pixels().astype(np.uint8), k).astype(bool)
            return 100 * (grown & body).sum() / body.sum(), 100 * (grown & floor).sum() / floor.sum()

        def grown_figure(c: Calibration) -> str:
            gc, gf = grown_figures(c)
            return f"{gc:.1f} % (floor {gf:.2f} %, mask_margin_px {margin})"

        fig["selfmask_body_coverage_grown_by_vision_margin"] = grown_figure(new)
        _, _, cal_a = run_setup([ROBOT / n for n in sess_a], start, tmp / "a.json", *force)
        _, _, cal_b = run_setup([ROBOT / n for n in sess_b], start, tmp / "b.json", *force)
        if cal_a is not None and cal_b is not None:
            fig["selfmask_iou_v4.6b_vs_v5.5b"] = f"{iou(cal_a.robot_pixels(), cal_b.robot_pixels()):.2f}"
        # the cues were tuned on frames 5-8 (v4.6b); frames 9-12 (v5.5b) are held out
        for tag, c in (("tuning_frames_5-8", cal_a), ("held_out_frames_9-12", cal_b)):
            if c is not None:
                cv_, fl_ = mask_figures(c, body, floor)
                fig[f"selfmask_body_coverage_{tag}"] = f"{cv_:.1f} %"
                fig[f"selfmask_floor_masked_{tag}"] = f"{fl_:.2f} %"
                fig[f"selfmask_body_coverage_grown_by_vision_margin_{tag}"] = grown_figure(c)
        if args.draw is not None:
            for tag, c, sel in (("all", new, names), ("frames_5-8", cal_a, sess_a), ("frames_9-12", cal_b, sess_b)):
                if c is not None:
                    draw_misses(args.draw / f"misses_{tag}.png", [cv2.imread(str(ROBOT / n)) for n in sel],
                                c.robot_pixels(), body, floor)
        if not args.no_cross_validation:  # the figure on other splits than the sessions
            held: dict[str, tuple[float, float, float, float]] = {}  # split: coverage, floor; grown: coverage, floor
            if cal_b is not None:
                held["frames_9-12"] = (*mask_figures(cal_b, body, floor), *grown_figures(cal_b))
            for tag, sel in cross_validation_splits(names).items():
                _, _, c = run_setup([ROBOT / n for n in sel], start, tmp / f"{tag}.json", *force)
                if c is None:
                    fig[f"selfmask_split_{tag}"] = "setup failed"
                    continue
                held[tag] = (*mask_figures(c, body, floor), *grown_figures(c))
                if args.draw is not None:
                    draw_misses(args.draw / f"misses_{tag}.png", [cv2.imread(str(ROBOT / n)) for n in sel],
                                c.robot_pixels(), body, floor)
            for tag, (cv_, fl_, gcv, gfl) in held.items():
                fig[f"selfmask_split_{tag}_body_coverage"] = f"{cv_:.1f} %"
                fig[f"selfmask_split_{tag}_floor_masked"] = f"{fl_:.2f} %"
                fig[f"selfmask_split_{tag}_body_coverage_grown"] = f"{gcv:.1f} %"
                fig[f"selfmask_split_{tag}_floor_masked_grown"] = f"{gfl:.2f} %"
            if held:
                figs = np.array(list(held.values()))

                def worst(col: int, best) -> str:  # the split of the worst figure in column col
                    return list(held)[int(best(figs[:, col]))]

                n_held = f"{len(held)} splits: frames 9-12, 4 of mixed sessions, 8 leave-one-out"
                fig["selfmask_body_coverage_worst_split"] = (f"{figs[:, 0].min():.1f} % "
                                                             f"({worst(0, np.argmin)}; {n_held})")
                fig["selfmask_floor_masked_worst_split"] = f"{figs[:, 1].max():.2f} % ({worst(1, np.argmax)})"
                fig["selfmask_body_coverage_grown_worst_split"] = (f"{figs[:, 2].min():.1f} % ({worst(2, np.argmin)}; "
                                                                   f"mask_margin_px {margin})")
                fig["selfmask_floor_masked_grown_worst_split"] = f"{figs[:, 3].max():.2f} % ({worst(3, np.argmax)})"
                fig["selfmask_splits_meeting_95_2"] = (f"{int(((figs[:, 0] >= 95) & (figs[:, 1] <= 2)).sum())}/{len(held)} "
                                                       f"(grown: {int(((figs[:, 2] >= 95) & (figs[:, 3] <= 2)).sum())})")
        scatter = [f"{edge_scatter_px(images, new):.2f} px (8 frames)"]
        for tag, c, sel in (("5-8", cal_a, sess_a), ("9-12", cal_b, sess_b)):
            if c is not None:
                scatter.append(f"{edge_scatter_px([cv2.imread(str(ROBOT / n)) for n in sel], c):.2f} px (frames {tag})")
        fig["selfmask_edge_scatter"] = ", ".join(scatter) + f"; mask_margin_px {margin}"

        # -- the vision stage on the 8 frames
        vision = Vision(new)
        results = [vision.process(img) for img in images]
        ranges = np.stack([r.scan.ranges for r in results])
        n_lines = ranges.shape[1]
        fig["frames_usable"] = f"{sum(r.ok for r in results)}/{len(results)}"
        fig["lines_usable"] = f"{vision.geometry.usable_count}/{n_lines}"
        fig["lines_within_0.40m"] = f"{100 * np.mean(ranges <= NEAR_M):.1f} %"
        fig["lines_blocked"] = f"{100 * np.mean(np.isfinite(ranges)):.1f} %"
        g = vision.geometry
        rows = np.arange(g.lines.n)
        first = np.minimum(g.line_start, g.lines.index.shape[1] - 1)
        su, sv = np.rint(g.lines.entry_px[rows, first].T).astype(int)
        ok_px = (su >= 0) & (su < body.shape[1]) & (sv >= 0) & (sv < body.shape[0])
        inside = np.zeros(g.lines.n, bool)
        inside[ok_px] = body[sv[ok_px], su[ok_px]]
        fig["lines_starting_inside_body"] = f"{int((inside & g.line_usable).sum())}/{g.lines.n} usable lines"
        stop_ball = cross_ball = 0
        for name, res in zip(names, results):
            if name in lab["balls"]:
                s, c = crosses_ball(res, tuple(lab["balls"][name]))
                stop_ball, cross_ball = stop_ball + s, cross_ball + c
        fig["lines_stopping_on_ball"] = f"{stop_ball} of {cross_ball} lines crossing it ({len(lab['balls'])} frames)"
        fig["lines_stopping_on_white_px"] = f"{sum(stops_on_white(r, img) for r, img in zip(results, images))} lines (8 frames)"

        # -- lighting
        for label, kind, k in LIGHTING:
            rel = [vision.process(relit(img, kind, k)) for img in images]
            rr = np.stack([r.scan.ranges for r in rel])
            both_inf = np.isinf(ranges) & np.isinf(rr)
            with np.errstate(invalid="ignore"):
                changed = ~both_inf & ~(np.abs(rr - ranges) <= CHANGE_M)
            fig[f"lines_changed_{label}"] = f"{100 * changed.mean():.1f} %"
            fig[f"frames_unusable_{label}"] = f"{sum(not r.ok for r in rel)}/{len(rel)}"

        # -- mixed sessions
        moved = []
        for n in sess_b:
            p = tmp / f"moved_{Path(n).stem}.png"
            cv2.imwrite(str(p), shifted(cv2.imread(str(ROBOT / n)), *SHIFT))
            moved.append(p)
        code_m, text_m, _ = run_setup([ROBOT / n for n in sess_a] + moved, start, tmp / "mixed.json")
        named = sum(p.name in text_m or p.stem in text_m for p in moved)
        fig["mixed_sessions_frames_named"] = f"{named}/{len(moved)} (exit {code_m}, {len(warnings_in(text_m))} warning lines)"
        bench_lab = labels(BENCH)
        bench_paths = [BENCH / n for n in bench_lab["frames"]]
        code_x, text_x, _ = run_setup(paths[:4] + bench_paths[:2], start, tmp / "sizes.json")
        fig["mixed_sizes_exit_status"] = f"{code_x} ({text_x.strip().splitlines()[-1][:90] if text_x.strip() else ''})"

        # -- the bench photos
        code_b, text_b, bench_new = run_setup(bench_paths, BENCH / "calibration_hyperbola.json", tmp / "bench.json")
        if code_b != 0 and setup_has_force():
            _, _, bench_new = run_setup(bench_paths, BENCH / "calibration_hyperbola.json", tmp / "bench.json",
                                             "--force")
        print("setup on the 4 bench photos:\n  " + "\n  ".join(text_b.strip().splitlines()))
        if bench_new is not None:
            cb, fb = mask_figures(bench_new, mask_png(BENCH / "body_mask.png"), mask_png(BENCH / "floor_mask.png"))
            fig["bench_selfmask_body_coverage"] = f"{cb:.1f} %" + (" (forced)" if code_b != 0 else "")
            fig["bench_selfmask_floor_masked"] = f"{fb:.2f} %" + (" (forced)" if code_b != 0 else "")
        refusal = next((ln.strip() for ln in text_b.splitlines() if "REFUSED" in ln), "")
        fig["bench_setup_exit_status"] = f"{code_b}" + (f" ({refusal[:80]}...)" if refusal else "")
        # the rim judged by hand (LABELS.md) kept: what the cues make of the photos then
        rim = bench_lab["rim_px"]
        data = json.loads((BENCH / "calibration_hyperbola.json").read_text())
        data.update(cx=rim["cx"], cy=rim["cy"], outer_radius_px=rim["r"] - 3.0)
        (tmp / "bench_rim.json").write_text(json.dumps(data))
        code_k, text_k, keep = run_setup(bench_paths, tmp / "bench_rim.json", tmp / "bench_keep.json", "--keep-rim")
        print("setup on the 4 bench photos, the rim judged by hand, --keep-rim:\n  "
              + "\n  ".join(text_k.strip().splitlines()))
        fig["bench_keep_rim_exit_status"] = f"{code_k} ({len(warnings_in(text_k))} warning lines)"
        if keep is not None:
            ck, fk = mask_figures(keep, mask_png(BENCH / "body_mask.png"), mask_png(BENCH / "floor_mask.png"))
            fig["bench_keep_rim_body_coverage"] = f"{ck:.1f} %"
            fig["bench_keep_rim_floor_masked"] = f"{fk:.2f} %"
        fig["bench_keep_rim_warns_of_the_hand"] = "yes" if "reaches from the centre" in text_k else "no"

    # -- distance models
    team, hyp = Calibration.load(team_cal), Calibration.load(hyp_cal)
    for d in (1.0, 4.0):
        fig[f"team_model_{d:g}m_at"] = f"{float(team.radius_for_floor_distance(d)):.1f} px"
        fig[f"hyperbola_guess_{d:g}m_at"] = f"{float(hyp.radius_for_floor_distance(d)):.1f} px"
    edge = lab["floor"]["r"]
    fig["team_model_distance_at_floor_edge"] = f"{float(team.floor_distance(edge)):.2f} m ({edge:g} px)"
    fig["hyperbola_guess_distance_at_floor_edge"] = f"{float(hyp.floor_distance(edge)):.2f} m ({edge:g} px)"

    print(f"({time.perf_counter() - t_start:.1f} s in all; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())})")
    for name, value in fig.items():
        print(f"{name}: {value}")
    print(f"load_average_1min: {os.getloadavg()[0]:.2f} (on {os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
