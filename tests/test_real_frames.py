"""Camera set-up and vision on real frames of a robot we did not build (data/real).

What holds today is tested plainly: the files are the ones their provenance names, the labels
are what they say, setup runs and finds the rim that was judged by hand, vision runs, bad input
is refused with a clear message, the team's distance polynomial reads as they wrote it.

The targets of issue 21 are tested as they are stated: the self-mask's coverage (on all 8 frames,
and on each session alone: the cues were tuned on v4.6b, v5.5b is held out and not met yet, an
``xfail(strict=True)`` with today's figure: an XPASS fails, so the mark comes off when it is met),
the lighting changes and the mixed sessions (benchmarks/real_frames.py prints the same figures).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from omnilab.camera.model import Calibration
from omnilab.cli import main
from omnilab.vision.stage import Vision

DATA = Path(__file__).resolve().parent.parent / "data" / "real"
ROBOT, BENCH = DATA / "omicron_robot", DATA / "omicron_bench"
# The frames themselves are not committed (other people's files stay out of this repository's
# history): PROVENANCE.md names each one's repository, path and commit. Without them these tests
# skip, saying so; the labels and calibrations drawn here are committed.
FRAMES_HERE = all((ROBOT / n).exists() for n in json.loads((ROBOT / "labels.json").read_text())["frames"])
pytestmark = pytest.mark.skipif(not FRAMES_HERE, reason="the real frames are not in data/real/ "
                                "(put them there from the sources data/real/PROVENANCE.md names)")


def _labels(folder: Path) -> dict:
    return json.loads((folder / "labels.json").read_text())


def _mask(path: Path) -> np.ndarray:
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) > 127


def _relit(img: np.ndarray, gain: float = 1.0, gamma: float = 1.0) -> np.ndarray:
    x = 255.0 * (img.astype(np.float32) * gain / 255.0) ** gamma
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def robot_setup(tmp_path_factory) -> tuple[Calibration, str]:
    """``omnilab camera setup`` on the 8 robot frames from the team-model calibration."""
    tmp = tmp_path_factory.mktemp("real")
    frames = [str(ROBOT / n) for n in _labels(ROBOT)["frames"]]
    out = tmp / "new.json"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["camera", "setup", *frames, "--calibration", str(ROBOT / "calibration_team_model.json"),
                     "--out", str(out)])
    assert code == 0
    return Calibration.load(out), buf.getvalue()


# -- the files -----------------------------------------------------------------------------------

def test_every_image_is_the_file_its_provenance_names_and_all_are_small() -> None:
    text = (DATA / "PROVENANCE.md").read_text()
    images = sorted(p for p in DATA.rglob("*.jpg"))
    assert len(images) == 12
    for p in images:
        raw = p.read_bytes()
        blob = hashlib.sha1(b"blob %d\0" % len(raw) + raw).hexdigest()  # git's object id of the bytes
        row = next((ln for ln in text.splitlines() if ln.startswith(f"| {p.name} |")), "")
        assert blob in row, f"{p.name}: git blob {blob} not in its PROVENANCE.md row"
        assert re.search(r"\b[0-9a-f]{40}\b.*\b[0-9a-f]{40}\b", row), f"{p.name}: no commit in its row"
    assert sum(p.stat().st_size for p in DATA.rglob("*") if p.is_file()) < 5_000_000
    assert "Mozilla Public License" in text


@pytest.mark.parametrize("folder", [ROBOT, BENCH], ids=["robot", "bench"])
def test_the_masks_are_the_labels_polygons_rasterised(folder: Path) -> None:
    lab = _labels(folder)
    w, h = lab["image_size"]
    body = np.zeros((h, w), np.uint8)
    for poly in lab["body"]:
        cv2.fillPoly(body, [np.array(poly, np.int32)], 255)
    assert np.array_equal(_mask(folder / "body_mask.png"), body > 0)
    floor = _mask(folder / "floor_mask.png")
    v, u = np.mgrid[0:h, 0:w]
    f = lab["floor"]
    assert not (floor & (body > 0)).any()
    assert not (floor & (np.hypot(u - f["cx"], v - f["cy"]) > f["r"])).any()
    for name in lab["frames"]:
        assert cv2.imread(str(folder / name)).shape == (h, w, 3)


def test_the_teams_polynomial_reads_as_they_wrote_it() -> None:
    # their omicam.ini, x = 300 px, by hand: -13.0953 + 0.193448*300 + 4.63181e-4*300^2
    # - 5.00165e-6*300^3 + 3.48778e-9*300^4 + 5.85543e-11*300^5
    # = -13.0953 + 58.0343 + 41.6863 - 135.0446 + 28.2510 + 142.2869 = 122.1186 cm
    team = Calibration.load(ROBOT / "calibration_team_model.json")
    assert float(team.floor_distance(300.0)) == pytest.approx(1.221186, abs=2e-6)
    assert team.distance_model.r_max_px == 384.0 and team.image_width == 791


# -- setup and vision on the robot's own frames ---------------------------------------------------

def test_setup_runs_and_finds_the_rim_judged_by_hand(robot_setup) -> None:
    cal, text = robot_setup
    rim = _labels(ROBOT)["rim_px"]
    assert "rim centre" in text
    assert np.hypot(cal.cx - rim["cx"], cal.cy - rim["cy"]) < 3.0
    assert abs(cal.outer_radius_px - rim["r"]) < 8.0
    assert cal.self_mask is not None and cal.self_mask.shape == (711, 791)
    assert cal.distance_model == Calibration.load(ROBOT / "calibration_team_model.json").distance_model


def test_vision_runs_on_every_robot_frame(robot_setup) -> None:
    cal, _ = robot_setup
    vision = Vision(cal)
    for name in _labels(ROBOT)["frames"]:
        res = vision.process(cv2.imread(str(ROBOT / name)))
        assert res.scan.ranges.shape == (120,)
        assert not np.isnan(res.scan.ranges).any()


def test_setup_refuses_frames_of_two_sizes_naming_them(tmp_path, capsys) -> None:
    frames = [str(ROBOT / "frame5.jpg"), str(ROBOT / "frame6.jpg"), str(BENCH / "WIN_20200226_17_57_41_Pro.jpg")]
    with pytest.raises(SystemExit, match=r"one size.*711, 791.*1072, 1920"):
        main(["camera", "setup", *frames, "--calibration", str(ROBOT / "calibration_team_model.json"),
              "--out", str(tmp_path / "x.json")])
    assert not (tmp_path / "x.json").exists()


def test_setup_refuses_a_calibration_of_another_image_size(tmp_path) -> None:
    frames = [str(BENCH / n) for n in _labels(BENCH)["frames"]]
    with pytest.raises(SystemExit, match=r"1920x1072 px but the calibration is for 791x711 px"):
        main(["camera", "setup", *frames, "--calibration", str(ROBOT / "calibration_team_model.json"),
              "--out", str(tmp_path / "x.json")])


def test_vision_refuses_a_frame_of_another_size_with_the_sizes(robot_setup) -> None:
    cal, _ = robot_setup
    with pytest.raises(ValueError, match="1920x1072"):
        Vision(cal).process(cv2.imread(str(BENCH / "WIN_20200226_17_57_41_Pro.jpg")))


def test_setup_refuses_the_hand_held_photos_saying_why_and_with_the_rim_by_hand_warns_of_the_hand(tmp_path) -> None:
    """The bench photos: the rim fit fails on every frame (bright room beyond the mirror, its glued
    edge), so setup refuses them and says what to do; with the rim judged by hand (LABELS.md) and
    --keep-rim it writes a mask, warning of the arm that holds the camera in every photo."""
    lab = _labels(BENCH)
    frames = [str(BENCH / n) for n in lab["frames"]]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["camera", "setup", *frames, "--calibration", str(BENCH / "calibration_hyperbola.json"),
                     "--out", str(tmp_path / "x.json")])
    assert code == 1 and not (tmp_path / "x.json").exists()
    assert "REFUSED: the mirror rim fitted on each frame disagrees" in buf.getvalue()
    assert "--keep-rim" in buf.getvalue()
    rim = lab["rim_px"]
    data = json.loads((BENCH / "calibration_hyperbola.json").read_text())
    data.update(cx=rim["cx"], cy=rim["cy"], outer_radius_px=rim["r"] - 3.0)
    (tmp_path / "rim.json").write_text(json.dumps(data))
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["camera", "setup", *frames, "--calibration", str(tmp_path / "rim.json"), "--keep-rim",
                     "--out", str(tmp_path / "x.json")])
    cal = Calibration.load(tmp_path / "x.json")
    assert code == 0 and (cal.cx, cal.cy) == (rim["cx"], rim["cy"])
    assert "WARNING: the mask reaches from the centre" in buf.getvalue()
    body = _mask(BENCH / "body_mask.png")
    assert (cal.robot_pixels() & body).sum() >= 0.9 * body.sum()


def test_no_ray_stops_on_the_camera_board_inside_the_ring_on_any_leave_one_out_set() -> None:
    """The camera's green board inside the ring passes for the carpet in 4 of the 8 frames; with 7 of
    them (frame 10 left out) the rays stopped there in most views and cut wedges into the ring, the
    inner radius falling to about 20 px. The hand-drawn body, seen from setup's centre, ends nowhere
    nearer than its camera ring's outer edge: the mask's nearest end (the inner radius, plus 1 px)
    must not fall far inside it."""
    from omnilab.camera.selfmask import body_end_radius, setup_camera

    names = [n for n in _labels(ROBOT)["frames"] if n != "frame10.jpg"]
    setup = setup_camera([cv2.imread(str(ROBOT / n)) for n in names],
                         Calibration.load(ROBOT / "calibration_team_model.json"))
    c = setup.calibration
    a = np.linspace(-np.pi, np.pi, 720, endpoint=False)
    drawn = body_end_radius(_mask(ROBOT / "body_mask.png"), c.cx, c.cy, a, c.outer_radius_px)
    assert c.inner_radius_px + 1.0 >= 0.9 * drawn.min(), (c.inner_radius_px, drawn.min())


# -- the targets ---------------------------------------------------------------------------

def test_target_self_mask_covers_the_body_and_spares_the_floor(robot_setup) -> None:
    """95 % of the hand-drawn body, at most 2 % of the floor (before the cues: 24.4 % / 4.5 %; before
    the body hull, which spans the clear plate left of the ring and the tab's side: 92.7 % / 0.0 %)."""
    cal, _ = robot_setup
    robot = cal.robot_pixels()
    body, floor = _mask(ROBOT / "body_mask.png"), _mask(ROBOT / "floor_mask.png")
    assert (robot & body).sum() >= 0.95 * body.sum()
    assert (robot & floor).sum() <= 0.02 * floor.sum()


@pytest.mark.parametrize("session", ["v4.6b", pytest.param("v5.5b", marks=pytest.mark.xfail(
    strict=True, reason="issue 21 target on the held-out frames 9-12: 94.5 % of the body (92.4 % before the body "
                        "hull; 95.7 % grown by the vision stage's mask_margin_px 2); what is missed is the clear "
                        "plate left of the ring (83 % of the miss), which shows only the carpet, as still as the "
                        "carpet around it and with no edge, in frames 9, 11, 12 (the body shape "
                        "wants what lies there in two views), and the tab's box below the rod, through which field "
                        "lines show in frames 7 and 10"))])
def test_target_self_mask_of_each_session_alone(session: str) -> None:
    """Setup on the 4 frames of one session. The cues were tuned on v4.6b (frames 5-8); v5.5b
    (frames 9-12) is held out: the honest figure."""
    from omnilab.camera.selfmask import setup_camera

    frames = [cv2.imread(str(ROBOT / n)) for n in _labels(ROBOT)["sessions"][session]]
    setup = setup_camera(frames, Calibration.load(ROBOT / "calibration_team_model.json"))
    body, floor = _mask(ROBOT / "body_mask.png"), _mask(ROBOT / "floor_mask.png")
    assert (setup.mask & body).sum() >= 0.95 * body.sum()
    assert (setup.mask & floor).sum() <= 0.02 * floor.sum()
    assert setup.ok and (setup.cues.hull & body).sum() > 0.02 * body.sum()


@pytest.mark.parametrize("session", ["v4.6b", "v5.5b"])
def test_target_the_pixels_the_vision_stage_leaves_out_cover_the_body_on_each_session_alone(session: str) -> None:
    """What the vision stage treats as the robot (the self-mask grown by its default ``mask_margin_px``, read
    off the stage's own tables) after setup on the 4 frames of one session, the other session held out: 95 %
    of the hand-drawn body, at most 2 % of the floor."""
    from omnilab.camera.selfmask import setup_camera
    from omnilab.vision.stage import vision_geometry

    frames = [cv2.imread(str(ROBOT / n)) for n in _labels(ROBOT)["sessions"][session]]
    setup = setup_camera(frames, Calibration.load(ROBOT / "calibration_team_model.json"))
    geo = vision_geometry(setup.calibration)
    r0, r1, c0, c1 = geo.roi
    robot = np.zeros(setup.mask.shape, dtype=bool)
    robot[r0:r1, c0:c1] = geo.robot_roi.astype(bool)
    body, floor = _mask(ROBOT / "body_mask.png"), _mask(ROBOT / "floor_mask.png")
    assert (robot & body).sum() >= 0.95 * body.sum(), (robot & body).sum() / body.sum()
    assert (robot & floor).sum() <= 0.02 * floor.sum(), (robot & floor).sum() / floor.sum()
    assert (setup.mask & body).sum() < (robot & body).sum()  # the margin adds to the saved mask


@pytest.mark.parametrize("left_out", ["frame5.jpg", "frame6.jpg", "frame7.jpg", "frame8.jpg", "frame9.jpg",
                                      "frame10.jpg", "frame11_edgecase.jpg", "frame12_edgecase.jpg"])
def test_target_self_mask_on_every_leave_one_out_set(left_out: str) -> None:
    """Setup on 7 of the 8 frames: 95 % of the hand-drawn body, at most 2 % of the floor on each of the
    8 sets (before the body shape cue 94.1-95.8 %: the clear plate left of the ring carries a load in 2
    or 3 of the 7 views, a minority the rays cue leaves out)."""
    from omnilab.camera.selfmask import setup_camera

    names = [n for n in _labels(ROBOT)["frames"] if n != left_out]
    setup = setup_camera([cv2.imread(str(ROBOT / n)) for n in names],
                         Calibration.load(ROBOT / "calibration_team_model.json"))
    body, floor = _mask(ROBOT / "body_mask.png"), _mask(ROBOT / "floor_mask.png")
    assert (setup.mask & body).sum() >= 0.95 * body.sum(), (setup.mask & body).sum() / body.sum()
    assert (setup.mask & floor).sum() <= 0.02 * floor.sum()
    assert setup.ok


def test_target_ranges_hold_under_lighting_changes(robot_setup) -> None:
    cal, _ = robot_setup
    vision = Vision(cal)
    images = [cv2.imread(str(ROBOT / n)) for n in _labels(ROBOT)["frames"]]
    base = np.stack([vision.process(img).scan.ranges for img in images])
    for gain, gamma in ((0.6, 1.0), (1.4, 1.0), (1.0, 0.7), (1.0, 1.5)):
        rr = np.stack([vision.process(_relit(img, gain, gamma)).scan.ranges for img in images])
        with np.errstate(invalid="ignore"):
            changed = ~(np.isinf(base) & np.isinf(rr)) & ~(np.abs(rr - base) <= 0.10)
        assert changed.mean() <= 0.05, (gain, gamma, changed.mean())


def test_target_setup_on_mixed_sessions_names_the_moved_frames(tmp_path, capsys) -> None:
    lab = _labels(ROBOT)
    frames = [str(ROBOT / n) for n in lab["sessions"]["v4.6b"]]
    moved = []
    for n in lab["sessions"]["v5.5b"]:  # as if the mirror had moved by (24, 18) px between sessions
        img = cv2.imread(str(ROBOT / n))
        p = tmp_path / f"moved_{n}"
        cv2.imwrite(str(p.with_suffix(".png")), cv2.warpAffine(img, np.float32([[1, 0, 24], [0, 1, 18]]),
                                                               (img.shape[1], img.shape[0])))
        moved.append(str(p.with_suffix(".png")))
    said = ""
    try:  # a warning (exit 0) or a refusal (SystemExit) will do, if it names the frames
        main(["camera", "setup", *frames, *moved, "--calibration", str(ROBOT / "calibration_team_model.json"),
              "--out", str(tmp_path / "x.json")])
    except SystemExit as exc:
        said = str(exc.code)
    cap = capsys.readouterr()
    said += cap.out + cap.err
    assert re.search(r"warn|refus|session", said, re.IGNORECASE)
    assert all(Path(m).name in said for m in moved)
