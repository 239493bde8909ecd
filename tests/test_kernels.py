"""The compiled fast paths (omnilab.planning.kernels, omnilab.sim.raycast) against their numpy
reference forms: bit for bit, as the planner's decisions must not depend on which one ran."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from omnilab.geometry import Pose2
from omnilab.planning.apf import APFParams, Repulsors, _local_minimum, _turn, apf_protect
from omnilab.planning.idwa import (
    IDWAParams,
    _square_cones,
    _square_terms,
    circular_runs,
    classify_lines,
    classify_windows,
    merge_runs,
)
from omnilab.planning.kernels import ahead_nearest
from omnilab.scan import Scan, line_angles
from omnilab.sim.field import Layout, exact_ranges, exact_ranges_reference, generate_layout

N = 120
ranges_st = st.lists(st.one_of(st.just(math.inf), st.floats(0.05, 4.0)), min_size=N, max_size=N)


@settings(max_examples=60)
@given(ranges=ranges_st, far=st.floats(0.3, 3.0), near=st.floats(0.3, 3.0),
       free=st.integers(1, 6), blocked=st.integers(1, 4))
def test_classify_windows_is_the_numpy_run_finding(ranges, far, near, free, blocked) -> None:
    p = IDWAParams(min_free_run=free, min_blocked_run=blocked)
    d = np.array(ranges)
    for (mask, runs), dist in zip(classify_windows(d, (far, near), p), (far, near)):
        raw = circular_runs(d < dist)
        assert runs == merge_runs(raw, N, free, blocked)
        assert np.array_equal(mask, classify_lines(d, dist, free, blocked))


@settings(max_examples=60)
@given(ranges=ranges_st, heading=st.floats(-4.0, 4.0), half=st.floats(0.01, 3.2))
def test_ahead_nearest_is_the_numpy_expression(ranges, heading, half) -> None:
    angles, d = line_angles(N), np.array(ranges)
    rel = np.abs((angles - heading + math.pi) % (2 * math.pi) - math.pi)
    ahead, k = ahead_nearest(angles, d, heading, half)
    assert ahead == float(np.minimum.reduce(d, initial=math.inf, where=rel <= half))
    assert k == int(rel.argmin())


def _literal_cones(d, terms, r):
    """The square rule's cone clipping as numpy expressions (the form before the kernels)."""
    rel = np.arctan2(terms[:4], d + terms[4:8])
    half_pi = 0.5 * np.pi
    floor = (d * terms[8] <= r) * half_pi
    return (np.maximum(np.minimum(rel.max(axis=0), half_pi), floor),
            np.maximum(np.minimum(-rel.min(axis=0), half_pi), floor))


def test_square_cones_are_the_numpy_expressions() -> None:
    rng = np.random.default_rng(7)
    a = rng.uniform(-math.pi, math.pi, (5, 40))
    d = rng.uniform(0.0, 3.0, (5, 40))
    d[0, :5] = [0.0, 0.1, 0.2, 0.3, 0.32]  # within the body and around its edge
    for r in (0.1, 0.325):
        terms = _square_terms(np.cos(a), np.sin(a), r)
        for got, want in zip(_square_cones(d, terms, r), _literal_cones(d, terms, r)):
            assert got.shape == want.shape and np.array_equal(got, want)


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
    assert set(seen) == {"ProtectedDebug", "ApfDebug", "Repulsors", "IDWADebug", "WindowResult", "FreeArea"}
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


@settings(max_examples=100, deadline=None)
@given(ranges=ranges_st, far=st.floats(0.3, 3.0), near=st.floats(0.3, 3.0), theta_v=angle_st,
       prev1=st.one_of(st.none(), angle_st), prev2=st.one_of(st.none(), angle_st),
       deflection=st.sampled_from(["atan", "asin", "square"]), heading=st.sampled_from(["paper", "team"]),
       choice=st.sampled_from(["paper", "team"]), chord=st.integers(1, 15), free=st.integers(1, 6),
       blocked=st.integers(1, 4), half1=st.floats(0.2, 2.0), wide=st.floats(0.0, 1.2),
       half2=st.floats(0.2, math.pi), hyst=st.sampled_from([0.0, 0.2094, 1.0]))
def test_compiled_windows_are_the_python_looks(ranges, far, near, theta_v, prev1, prev2, deflection, heading,
                                                 choice, chord, free, blocked, half1, wide, half2, hyst) -> None:
    """plan_windows' kernels (merged_runs, square_gather and square_looks for the square rule;
    merged_runs, area_todo, the bounds kernels and window_looks for the others) build the records, the heading
    and the ahead cone the Python looks build (run_window on area_bounds' dicts, free_areas,
    choose_area, the fallback, ahead_nearest), bit for bit."""
    from omnilab.planning.idwa import plan_windows, plan_windows_reference

    p = IDWAParams(deflection=deflection, heading_rule=heading, choice_rule=choice, chord_lines=chord,
                   min_free_run=free, min_blocked_run=blocked, far_half_sector=half1,
                   far_wide_half_sector=min(half1 + wide, math.pi), near_half_sector=half2, hysteresis=hyst)
    near, far = min(near, far), max(near, far)
    angles = line_angles(N)
    d = np.array(ranges)
    args = (d, angles, far, near, theta_v, (prev1, prev2), p)
    assert _same(plan_windows(*args), plan_windows_reference(*args))


def test_compiled_windows_on_simulated_scans() -> None:
    """The same on the simulator's scans (the real mix of free areas), with and without hysteresis."""
    from omnilab.planning.idwa import plan_windows, plan_windows_reference

    angles = line_angles(N)
    for seed in (0, 4):
        lay = generate_layout(seed)
        for x in np.linspace(-2.0, 1.8, 10):
            pose = Pose2(float(x), 0.2 * math.sin(3 * x), 0.1 * x)
            r, b = exact_ranges(lay, pose, angles)
            d = np.minimum(r, b)
            goal = pose.to_local(lay.field.destination[None])[0]
            tv = math.atan2(goal[1], goal[0])
            for p in (IDWAParams(), IDWAParams(deflection="square", chord_lines=5)):
                for prev in ((None, None), (tv + 0.3, tv - 0.1)):
                    args = (d, angles, p.far_distance, p.near_distance, tv, prev, p)
                    assert _same(plan_windows(*args), plan_windows_reference(*args))
