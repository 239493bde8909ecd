"""Frame health: frames that cannot be seen in stop the base (white, uniform grey, dark, frozen,
stale), healthy frames drive; SPA in the pipeline is the planner that would otherwise drive."""

import cv2
import numpy as np
import pytest

from omnilab.camera.model import load_calibration
from omnilab.geometry import Pose2
from omnilab.params import ParamsError
from omnilab.pipeline import Pipeline
from omnilab.planning.spa import SPA
from omnilab.sim.field import generate_layout
from omnilab.sim.render import OmniCamera, RenderOptions
from omnilab.vision.health import FrameWatch, HealthParams, check_image, contrast_of, frame_digest
from omnilab.vision.stage import Vision, VisionParams

CAL = load_calibration()
GOAL = np.array([3.0, 0.0])
STILL = np.zeros(3)


def _pipeline(health: HealthParams | None = None) -> Pipeline:
    params = VisionParams() if health is None else VisionParams(health=health)
    return Pipeline(SPA(), Vision(CAL, params))


def _frame(seed: int = 1, noise: float = 2.0) -> np.ndarray:
    cam = OmniCamera(CAL, generate_layout(seed), RenderOptions(noise_std=noise, seed=seed))
    return cam.render(Pose2(-2.1, 0.0, 0.0)).image


def _moves(res) -> bool:
    c = res.command
    return bool(np.hypot(c.vx, c.vy) > 0.01)


def test_a_good_frame_drives_and_white_grey_black_frames_stop_with_the_reason() -> None:
    pipe = _pipeline()
    good = pipe.step(_frame(), GOAL, STILL, 0.05, time=0.0)
    assert good.problem == "" and _moves(good)
    for image, word in ((np.full((493, 659, 3), 255, np.uint8), "washed out"),
                        (np.full((493, 659, 3), 128, np.uint8), "uniform"),
                        (np.full((493, 659, 3), (60, 60, 200), np.uint8), "uniform"),
                        (np.zeros((493, 659, 3), np.uint8), "too dark")):
        res = _pipeline().step(image, GOAL, STILL, 0.05)
        assert word in res.problem, res.problem
        assert res.command.vx == 0 and res.command.vy == 0 and res.command.omega == 0
        assert "frame unusable" in str(res.plan.debug)
        assert not res.vision.ok


def test_without_the_health_check_spa_would_drive_on_a_white_frame() -> None:
    """The reason for the checks: a white frame has no black pixel, so the scan is empty and SPA
    drives full speed ahead (the planner alone, on the same scan)."""
    res = _pipeline().step(np.full((493, 659, 3), 255, np.uint8), GOAL, STILL, 0.05)
    scan_seen = res.scan
    assert np.all(np.isinf(scan_seen.ranges))
    raw = SPA().step(scan_seen, GOAL, STILL, 0.05)
    assert np.hypot(raw.command.vx, raw.command.vy) > 0.01


def test_frozen_frames_stop_after_frozen_frames_and_a_new_frame_drives_again() -> None:
    pipe = _pipeline(HealthParams(frozen_frames=4))
    img = _frame()
    out = [pipe.step(img, GOAL, STILL, 0.05, time=k * 0.066) for k in range(5)]
    assert [bool(r.problem) for r in out] == [False, False, False, True, True]
    assert "frozen" in out[3].problem and not _moves(out[4])
    fresh = pipe.step(_frame(noise=2.0, seed=1) ^ np.uint8(1), GOAL, STILL, 0.05, time=0.4)
    assert fresh.problem == "" and _moves(fresh)


def test_stale_frames_stop_when_the_caller_gives_the_time() -> None:
    pipe = _pipeline(HealthParams(max_age=0.2))
    img = _frame()
    assert pipe.step(img, GOAL, STILL, 0.05, time=1.0, now=1.1).problem == ""
    old = pipe.step(img ^ np.uint8(2), GOAL, STILL, 0.05, time=1.0, now=1.35)
    assert "stale" in old.problem and not _moves(old)
    # without `now`, the age is not checked (a replay or a simulation in its own time)
    assert pipe.step(img ^ np.uint8(4), GOAL, STILL, 0.05, time=1.0).problem == ""


def test_watch_counts_repeats_and_digest_tells_frames_apart() -> None:
    a = np.random.default_rng(0).integers(0, 255, (50, 60, 3), dtype=np.uint8)
    b = a.copy()
    b[8, 5, 1] ^= 1  # one pixel on a sampled row
    assert frame_digest(a) == frame_digest(a.copy()) != frame_digest(b)
    w = FrameWatch(HealthParams(frozen_frames=3))
    assert [w.update(frame_digest(x), 0.0) == "" for x in (a, a, a, b, b)] == [True, True, False, True, True]
    with pytest.raises(ParamsError, match="frozen_frames"):
        HealthParams(frozen_frames=1)


def test_image_checks_measure_what_they_say() -> None:
    img = _frame()
    ok = check_image(img)
    assert ok.ok and ok.contrast > 10
    half = img.copy()
    half[:, :] = (250, 252, 251)
    assert not check_image(half).ok and check_image(half).bright_fraction > 0.99
    dim = (img // 8).astype(np.uint8)
    assert "too dark" in check_image(dim).problem


def _contrast_numpy(img, step):
    """The channels' std over the grid from their exact integer sums, as OpenCV's meanStdDev forms it."""
    x = img[::step, ::step].reshape(-1, 3).astype(np.int64)
    scale = 1.0 / x.shape[0]
    m = x.sum(axis=0) * scale
    return float(np.sqrt(np.maximum((x * x).sum(axis=0) * scale - m * m, 0.0)).max())


@pytest.mark.parametrize("step", [1, 5, 8])
def test_contrast_is_opencvs_std_of_the_strided_grid(step) -> None:
    """Bit for bit the integer-sum form; OpenCV's meanStdDev the same at the default grid step and on
    small grids, and within a few units in the last place on the whole 659 x 493 frame (step 1, where
    OpenCV sums the frame in another order)."""
    rng = np.random.default_rng(step)
    for shape in ((493, 659, 3), (37, 50, 3), (1, 1, 3)):
        for img in (rng.integers(0, 256, shape, dtype=np.uint8), rng.integers(0, 256, shape, dtype=np.uint8) // 7):
            for view in (img, img[:, ::-1]):  # contiguous, and not
                got = contrast_of(view, step)
                assert got == _contrast_numpy(view, step)
                want = float(cv2.meanStdDev(np.ascontiguousarray(view[::step, ::step]))[1].max())
                if step == 1 and shape[0] > 100:
                    assert got == pytest.approx(want, rel=1e-14)
                else:
                    assert got == want


def test_problem_kinds_and_carry_verdict_validation() -> None:
    from omnilab.vision.health import problem_kind

    p = HealthParams(frozen_frames=2, max_age=0.5)
    w = FrameWatch(p)
    assert problem_kind(w.frozen(b"a")) == "" and problem_kind(w.frozen(b"a")) == "frozen"
    assert problem_kind(w.stale(0.51)) == "stale" and w.stale(0.5) == "" and problem_kind(w.stale(float("nan"))) == "stale"
    img = np.full((40, 40, 3), 255, np.uint8)
    assert problem_kind(check_image(img).problem) == "washed out"
    assert problem_kind(check_image(np.zeros_like(img)).problem) == "dark"
    assert problem_kind(check_image(np.full_like(img, 128)).problem) == "uniform"
    assert problem_kind("self-mask leaves 9 scan lines ...") == "unusable" and problem_kind("") == ""
    with pytest.raises(ParamsError, match="carry_verdict"):
        HealthParams(carry_verdict="yes")
