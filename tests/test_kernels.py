"""The compiled paths against their plain-numpy readings, bit for bit: the IDWA's windows
(omnilab/planning/idwa, compiled) against tests/idwa_reference.py on scans from simulator runs
and on Hypothesis scans; the APF protection and the ray cast (omnilab.sim.raycast) against their
numpy array forms."""

import math

import idwa_reference as reference
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from omnilab.geometry import Pose2
from omnilab.planning.apf import APFParams, Repulsors, _local_minimum, _turn, apf_protect
from omnilab.planning.idwa import IDWAParams, plan_windows
from omnilab.planning.idwa.params import Crossed
from omnilab.scan import Scan, line_angles
from omnilab.sim.field import Layout, exact_ranges, exact_ranges_reference, generate_layout

N = 120
ranges_st = st.lists(st.one_of(st.just(math.inf), st.floats(0.05, 4.0)), min_size=N, max_size=N)


def _literal_protect(v_new, scan, p):
    """apf_protect's paper form with the closest repulsion, as array expressions."""
    kinds = [(scan.ranges, 1.0), (scan.boundary, p.boundary_gain)] if p.boundary_gain != 0 else [(scan.ranges, 1.0)]
    lines = [(k, g, r) for r, g in kinds for k in [int(r.argmin())] if r[k] <= p.safe_distance]
    rep = Repulsors(np.array([scan.angles[k] for k, _, _ in lines], dtype=float),
                    np.array([r[k] for k, _, r in lines], dtype=float), np.zeros(len(lines), np.int8),
                    np.array([g for _, g, _ in lines], dtype=float))
    gain = p.beta_omni * p.speed * rep.gain * (rep.distances - p.safe_distance)
    forces = gain[:, None] * rep.directions
    return p.alpha * v_new + (forces.sum(axis=0) if forces.size else np.zeros(2)), forces


@settings(max_examples=60)
@given(ranges=ranges_st, bound=ranges_st, v=st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)),
       gain=st.sampled_from([0.0, 0.5, 1.0]))
def test_closest_protection_is_the_array_form(ranges, bound, v, gain) -> None:
    p = APFParams(boundary_gain=gain)
    scan = Scan.from_ranges(np.array(ranges), np.array(bound))
    velocity, dbg = apf_protect(np.array(v), scan, p)
    want, forces = _literal_protect(np.array(v), scan, p)
    assert np.array_equal(velocity, want) and np.array_equal(dbg.forces, forces)
    assert dbg.forces.shape == forces.shape and np.array_equal(dbg.force, want)
    attraction = p.alpha * np.array(v)
    assert np.array_equal(dbg.attraction, attraction)
    assert np.array_equal(dbg.repulsion, forces.sum(axis=0) if forces.size else np.zeros(2))
    assert _same(dbg.turn, _turn(attraction, want))  # the debug-only values, from the separate arrays
    assert dbg.local_minimum is _local_minimum(attraction, want, p.local_min_ratio)


@pytest.mark.parametrize("seed", [0, 3, 11])
def test_exact_ranges_are_the_numpy_ray_cast(seed) -> None:
    lay = generate_layout(seed)
    rng = np.random.default_rng(seed)
    poses = [Pose2(float(lay.centers[0, 0]), float(lay.centers[0, 1]), 0.3)]  # inside a box: all 0
    poses += [Pose2(float(rng.uniform(-3, 3)), float(rng.uniform(-1.5, 1.5)), float(rng.uniform(-4, 4)))
              for _ in range(40)]
    empty = Layout(np.zeros((0, 2)), np.zeros(0), lay.size, lay.height, lay.field, None)
    for layout in (lay, empty):
        for pose in poses:
            for n, max_range in ((120, 4.0), (7, 1.0), (360, 10.0)):
                got = exact_ranges(layout, pose, line_angles(n), max_range)
                want = exact_ranges_reference(layout, pose, line_angles(n), max_range)
                assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    assert np.all(exact_ranges(lay, poses[0], line_angles(N))[0] == 0.0)


def test_records_built_without_init_hold_every_field() -> None:
    """make_record's records (the planners' debug records) carry exactly their dataclass fields
    and are what the generated __init__ builds from the same values."""
    import dataclasses

    from omnilab.planning.methods import load_method_params
    from omnilab.planning.spa import SPA

    spa = SPA(load_method_params("spa"))
    lay = generate_layout(2)
    seen = {}
    for x in np.linspace(-2.0, 1.8, 6):
        pose = Pose2(float(x), 0.0, 0.0)
        r, b = exact_ranges(lay, pose, line_angles(N))
        dbg = spa.step(Scan.from_ranges(r, b), pose.to_local(lay.field.destination[None])[0],
                       np.array([0.2, 0.0, 0.0]), 0.05).debug
        idwa = dbg.inner
        for rec in (dbg, dbg.apf, dbg.apf.repulsors, idwa, idwa.window1, idwa.window2,
                    *idwa.window1.areas, *idwa.window2.areas):
            seen[type(rec).__name__] = rec
    from omnilab.loop import Frame
    from omnilab.pipeline import Pipeline

    pipeline = Pipeline(spa)
    scan = Scan.from_ranges(*exact_ranges(lay, Pose2(-1.0, 0.0, 0.0), line_angles(N)))
    for pr in (pipeline.step(scan, np.array([3.0, 0.0]), np.zeros(3), 0.05),
               pipeline.tick(Frame(scan, 0, 0.0, 0.0), 0.05, np.array([3.0, 0.0]), np.zeros(3), 0.05)):
        seen[type(pr).__name__ + str(pr.frame_index)] = pr
    assert set(seen) == {"ProtectedDebug", "ApfDebug", "Repulsors", "IDWADebug", "WindowResult", "FreeArea",
                         "PipelineResultNone", "PipelineResult0"}
    for rec in seen.values():
        names = [f.name for f in dataclasses.fields(rec)]
        assert sorted(vars(rec)) == sorted(names)
        again = type(rec)(**{k: getattr(rec, k) for k in names})
        assert all(getattr(again, k) is getattr(rec, k) for k in names)


def _same(a, b) -> bool:
    """Bit-for-bit equality of records, tuples, arrays and floats (NaN equals NaN; the sign of
    zero and the Python type count)."""
    import dataclasses

    if isinstance(a, np.ndarray):
        return (isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
                and a.tobytes() == b.tobytes())
    if isinstance(a, float):
        return type(b) is float and (math.isnan(a) and math.isnan(b) or
                                     (a == b and math.copysign(1.0, a) == math.copysign(1.0, b)))
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(_same(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a))
    return type(a) is type(b) and a == b


angle_st = st.floats(-math.pi, math.pi)


def assert_bit_for_bit(a, b) -> None:
    """The compiled windows' decision ``a`` is the reference's ``b``, every record and value."""
    for name in ("window1", "window2", "heading", "fallback", "ahead", "heading_line", "narrow_found"):
        assert _same(getattr(a, name), getattr(b, name)), name


def both(d, angles, far, near, theta_v, previous, p, may_widen=True, keep_wide=False):
    """(compiled, reference) decisions of one step's windows."""
    return (plan_windows(d, angles, far, near, theta_v, previous, p, may_widen, keep_wide),
            reference.plan_windows(d, angles, far, near, theta_v, previous, p, may_widen, keep_wide))


@settings(max_examples=150, deadline=None)
@given(ranges=ranges_st, far=st.floats(0.3, 3.0), near=st.floats(0.3, 3.0), theta_v=angle_st,
       prev1=st.one_of(st.none(), angle_st), prev2=st.one_of(st.none(), angle_st),
       deflection=st.sampled_from(["atan", "asin", "square"]), heading=st.sampled_from(["paper", "team"]),
       choice=st.sampled_from(["paper", "team"]), chord=st.integers(1, 15), free=st.integers(1, 6),
       blocked=st.integers(1, 4), half1=st.floats(0.2, 2.0), wide=st.floats(0.0, 1.2),
       half2=st.floats(0.2, math.pi), hyst=st.sampled_from([0.0, 0.2094, 1.0]), may_widen=st.booleans(),
       keep_wide=st.booleans(), crossed=st.sampled_from(["middle", "nearer", "weighted"]))
def test_windows_are_the_reference_on_hypothesis_scans(ranges, far, near, theta_v, prev1, prev2, deflection,
                                                       heading, choice, chord, free, blocked, half1, wide,
                                                       half2, hyst, may_widen, keep_wide, crossed) -> None:
    p = IDWAParams(deflection=deflection, heading_rule=heading, choice_rule=choice, chord_lines=chord,
                   min_free_run=free, min_blocked_run=blocked, far_half_sector=half1,
                   far_wide_half_sector=min(half1 + wide, math.pi), near_half_sector=half2, hysteresis=hyst,
                   crossed=Crossed(crossed))
    near, far = min(near, far), max(near, far)
    assert_bit_for_bit(*both(np.array(ranges), line_angles(N), far, near, theta_v, (prev1, prev2), p, may_widen,
                             keep_wide))


def _simulator_corpus(seeds=(0, 4, 129), seconds=12.0):
    """Every plan_windows call of closed-loop SPA trials (the packaged file) on the simulator:
    the scans, goals and remembered headings the planner really meets."""
    import omnilab.planning.idwa.planner as planner_module
    from omnilab.runfile import RunConfig
    from omnilab.sim.trial import run_trial

    calls = []
    original = planner_module.plan_windows

    def recording(*args):
        calls.append(args)
        return original(*args)

    planner_module.plan_windows = recording
    try:
        for seed in seeds:
            run_trial(RunConfig(method="spa").with_seed(seed).updated(time_limit=seconds))
    finally:
        planner_module.plan_windows = original
    return calls


def test_windows_are_the_reference_on_simulator_runs() -> None:
    """The corpus that once told the compiled twin from the readable form (a ``deflected`` flag
    on a target 2e-15 rad from an area's edge, from the last bit of numpy's atan2): one source
    now, held to the reference bit for bit under every rule."""
    calls = _simulator_corpus()
    assert len(calls) > 300
    for d, angles, far, near, theta_v, previous, p, *rest in calls:
        for q in (p, p.replace(deflection="atan", clearance=0.1), p.replace(deflection="asin"),
                  p.replace(choice_rule="team", heading_rule="team"), p.replace(crossed=Crossed("nearer")),
                  p.replace(crossed=Crossed("weighted"))):
            assert_bit_for_bit(*both(d, angles, far, near, theta_v, previous, q, *rest))
    # the corpus meets areas whose edges cross (where the crossed rules differ)
    assert any(plan_windows(d, angles, far, near, theta_v, previous, p).heading
               != plan_windows(d, angles, far, near, theta_v, previous, p.replace(crossed=Crossed("weighted"))).heading
               for d, angles, far, near, theta_v, previous, p, *_ in calls)


def test_reference_functions_are_the_c_librarys() -> None:
    """The reference's arctan, arcsin, arctan2 are the C library's (math's), value for value,
    and differ from numpy's own loops only in the last bit where they differ at all."""
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-5, 5, 2000), rng.uniform(-5, 5, 2000)
    assert np.array_equal(reference.arctan2(y, x), [math.atan2(a, b) for a, b in zip(y, x)])
    assert np.array_equal(reference.arctan(x), [math.atan(a) for a in x])
    assert np.array_equal(reference.arcsin(x / 5), [math.asin(a / 5) for a in x])
    assert np.max(np.abs(reference.arctan2(y, x) - np.arctan2(y, x))) <= 4.5e-16
