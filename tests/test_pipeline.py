"""The per-frame pipeline: scans pass straight to the planner, images go through vision first."""

from dataclasses import dataclass

import numpy as np
import pytest

from omnilab.pipeline import Pipeline, PipelineError
from omnilab.planning.base import Command, PlanResult, VelocityLimits
from omnilab.scan import Scan


class Recorder:
    """A planner that records what it was given and answers with a fixed command."""

    name = "recorder"
    limits = VelocityLimits()

    def __init__(self) -> None:
        self.calls = []
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def step(self, scan, goal_robot, velocity_robot, dt):
        self.calls.append((scan, np.array(goal_robot), np.array(velocity_robot), dt))
        return PlanResult(Command(0.1, -0.05, 0.0), debug="dbg")


@dataclass
class FakeVisionResult:
    scan: Scan


class FakeVision:
    """Turns an image into a scan whose ranges are the image's mean grey level / 100 (m)."""

    def __init__(self) -> None:
        self.times = []

    def process(self, image, time=0.0):
        self.times.append(time)
        return FakeVisionResult(Scan.from_ranges(np.full(8, image.mean() / 100.0), time=time))


def test_scan_source_skips_vision_and_reaches_the_planner_unchanged():
    planner = Recorder()
    scan = Scan.from_ranges(np.array([1.0, 2.0, np.inf, 0.5]))
    res = Pipeline(planner).step(scan, np.array([2.0, 0.5]), np.array([0.1, 0.0, 0.2]), 0.05, time=1.5)
    assert res.vision is None
    assert res.scan is scan
    assert res.command == Command(0.1, -0.05, 0.0)
    assert res.plan.debug == "dbg"
    got_scan, goal, vel, dt = planner.calls[0]
    assert got_scan is scan and dt == 0.05
    np.testing.assert_array_equal(goal, [2.0, 0.5])
    np.testing.assert_array_equal(vel, [0.1, 0.0, 0.2])
    assert res.time == 1.5


def test_image_source_goes_through_vision_with_its_capture_time():
    planner, vision = Recorder(), FakeVision()
    image = np.full((10, 12, 3), 150, dtype=np.uint8)
    res = Pipeline(planner, vision).step(image, np.array([1.0, 0.0]), np.zeros(3), 0.1, time=2.25)
    assert vision.times == [2.25]
    np.testing.assert_allclose(res.scan.ranges, 1.5)
    assert planner.calls[0][0] is res.scan
    assert isinstance(res.vision, FakeVisionResult)


def test_reset_reaches_the_planner():
    planner = Recorder()
    Pipeline(planner).reset()
    assert planner.resets == 1


@pytest.mark.parametrize("bad", [np.zeros((10, 12), np.uint8), np.zeros((10, 12, 3), np.float32),
                                 np.zeros((10, 12, 4), np.uint8)])
def test_bad_images_are_refused_by_name(bad):
    with pytest.raises(PipelineError, match="uint8 BGR"):
        Pipeline(Recorder(), FakeVision()).step(bad, np.zeros(2), np.zeros(3), 0.1)


def test_image_without_vision_stage_is_refused():
    with pytest.raises(PipelineError, match="no vision stage"):
        Pipeline(Recorder()).step(np.zeros((4, 4, 3), np.uint8), np.zeros(2), np.zeros(3), 0.1)


@pytest.mark.parametrize("goal,vel,dt,match", [
    (np.array([np.nan, 0.0]), np.zeros(3), 0.1, "goal_robot"),
    (np.zeros(3), np.zeros(3), 0.1, "goal_robot"),
    (np.zeros(2), np.zeros(2), 0.1, "velocity_robot"),
    (np.zeros(2), np.zeros(3), 0.0, "dt"),
])
def test_bad_arguments_are_named(goal, vel, dt, match):
    scan = Scan.from_ranges(np.ones(4))
    with pytest.raises(PipelineError, match=match):
        Pipeline(Recorder()).step(scan, goal, vel, dt)


def test_an_unusable_frame_stops_the_robot_without_asking_the_planner():
    class Broken(FakeVision):
        def process(self, image, time=0.0):
            r = super().process(image, time)
            r.ok, r.problem = False, "lens cap on"
            return r

    planner = Recorder()
    res = Pipeline(planner, Broken()).step(np.zeros((4, 4, 3), np.uint8), np.ones(2), np.zeros(3), 0.1)
    assert res.command == Command() and planner.calls == []
    assert "lens cap on" in res.plan.debug


def test_warm_up_compiles_every_kernel_a_run_uses_and_leaves_the_pipeline_as_new(tmp_path):
    """In a fresh process (nothing compiled or loaded yet), warm_up on the realistic camera's
    pipeline (self-mask, sub-pixel edges, mount estimates) gives every vision and planner kernel a
    compiled signature; and the planner is reset after its step."""
    import subprocess
    import sys

    code = """
import numpy as np
from omnilab.vision import kernels as vision_kernels
from omnilab.planning.idwa import windows as kernels
from omnilab.pipeline import Pipeline
from omnilab.runfile import RunConfig
from omnilab.sim.camera_presets import realistic_vision_calibration, realistic_vision_params
from omnilab.vision.stage import Vision
cfg = RunConfig(method="spa", perception="camera")
p = Pipeline(cfg.build_planner(), Vision(realistic_vision_calibration(), realistic_vision_params()))
names = ("line_pass", "obstacle_pass", "levels_pass", "scan_pass", "grid_contrast")  # scan_pass: edges, mounts
assert not any(getattr(vision_kernels, n).signatures for n in names)
p.warm_up()
print([n for n in names if not getattr(vision_kernels, n).signatures])
print(sum(bool(f.signatures) for f in vars(kernels).values() if hasattr(f, "signatures")))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    missing, planner_kernels = out.stdout.split("\n")[:2]
    assert missing == "[]" and int(planner_kernels) > 0

    # and the planner is asked once, then reset: the next run starts as new
    planner = Recorder()
    order = []
    planner.reset = lambda: order.append("reset")
    step = planner.step
    planner.step = lambda *a: (order.append("step"), step(*a))[1]
    Pipeline(planner).warm_up()
    assert order == ["step", "reset"] and np.isinf(planner.calls[0][0].ranges).all()
