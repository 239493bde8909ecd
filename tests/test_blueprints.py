"""Every notebook's viewer layout keeps image space (px) and metric space (m) apart and shows a
few grouped plots, not one per scalar (issue 14: notebook 05 once put the 659 x 493 px image and
the 6 m field into one view, with nine tiny plots around them)."""

import pytest

from omnilab.viz import CAMERA, FIELD, PLOTS, ROBOT
from omnilab.viz import blueprints as bp

LAYOUTS = {
    "01": bp.calibration_01(), "02": bp.vision_02(), "03": bp.dwa_03(), "04": bp.apf_04(),
    "05": bp.spa_05(), "06": bp.challenge_06(("spa", "dwa_apf", "apf", "dwa")),
}


def _views(node):
    if hasattr(node, "class_identifier"):  # a view (its ``contents`` are entity queries)
        return [node]
    return [v for c in node.contents for v in _views(c)]


def _space(origin: str) -> str:
    root = origin.strip("/").split("/")[0]
    return root.split("_")[0]


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_each_spatial_view_holds_one_space(name: str) -> None:
    views = _views(LAYOUTS[name].root_container)
    spatial = [v for v in views if v.class_identifier == "2D"]
    assert spatial, f"notebook {name}: no 2-D view"
    for v in spatial:
        assert _space(v.origin) in (CAMERA, FIELD, ROBOT), f"notebook {name}: view {v.name!r} spans {v.origin!r}"
        unit = "px" if _space(v.origin) == CAMERA else "m"
        assert f"{unit})" in v.name or f"{unit}," in v.name, f"notebook {name}: view {v.name!r} does not say its unit ({unit})"


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_plots_are_grouped_a_few_to_a_notebook(name: str) -> None:
    views = _views(LAYOUTS[name].root_container)
    series = [v for v in views if v.class_identifier == "TimeSeries"]
    assert len(series) <= 4, f"notebook {name}: {len(series)} time-series views"
    assert LAYOUTS[name].collapse_panels is not None


def test_notebook_05_shows_windows_field_and_image_apart() -> None:
    views = _views(LAYOUTS["05"].root_container)
    spaces = sorted(_space(v.origin) for v in views if v.class_identifier == "2D")
    assert spaces == sorted([ROBOT, FIELD, CAMERA])
    series = [v for v in views if v.class_identifier == "TimeSeries"]
    for v in series:  # each names its scalars, all under plots/
        assert v.contents and all(str(q).startswith(f"{PLOTS}/") for q in v.contents), v.contents


def test_trial_logger_without_debug_keeps_the_field_and_drops_the_planner_and_robot_frame_records(tmp_path) -> None:
    """Notebook 06 logs four trials side by side with ``debug=False``: the fields, paths and speeds
    its layout shows are there; the windows/arcs/forces and robot-frame scans it does not show are not."""
    from omnilab import viz
    from omnilab.runfile import RunConfig
    from omnilab.sim.trial import run_trial
    from omnilab.viz.challenge import TrialLogger

    run = RunConfig(method="spa").with_seed(1).updated(time_limit=1.0)
    found = {}
    for debug in (True, False):
        path = tmp_path / f"debug_{debug}.rrd"
        rec = viz.new_recording("t", path)
        run_trial(run, hooks=[TrialLogger(rec, suffix="_spa", debug=debug)])
        viz.close(rec)
        found[debug] = set(viz.recorded_entities(path))
    for needed in ("/field_spa/path/0", "/field_spa/robot/footprint", "/field_spa/scan", "/plots_spa/speed"):
        assert needed in found[False] and needed in found[True], needed
    assert {"/robot_spa/idwa/window1", "/robot_spa/apf/force", "/robot_spa/scan", "/robot_spa/command"} <= found[True]
    # without debug, nothing in the robot frame: the comparison's views show the field alone
    assert not any(e.startswith("/robot_spa") for e in found[False]), sorted(found[False])
