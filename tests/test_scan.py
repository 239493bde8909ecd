import numpy as np
import pytest

from omnilab.scan import Scan, line_angles


def test_line_angles_front_first_ccw():
    a = line_angles(120)
    assert a[0] == 0.0 and np.isclose(a[1], np.deg2rad(3.0)) and np.isclose(a[30], np.pi / 2)


def test_scan_from_ranges_and_points():
    r = np.full(8, np.inf)
    r[2] = 1.0  # 90 degrees: left
    s = Scan.from_ranges(r, max_range=3.0)
    assert s.valid.sum() == 1
    assert np.allclose(s.points(), [[0.0, 1.0]], atol=1e-12)
    assert s.nearest() == (1.0, pytest.approx(np.pi / 2))


def test_beyond_max_range_is_nothing_seen():
    s = Scan.from_ranges(np.array([1.0, 5.0, 2.0, 3.5]), max_range=3.0)
    assert list(s.valid) == [True, False, True, False]


@pytest.mark.parametrize("bad,msg", [
    (np.array([1.0, np.nan, 1.0, 1.0]), "NaN"),
    (np.array([1.0, -1.0, 1.0, 1.0]), "negative"),
    (np.ones(3), "at least 4"),
])
def test_bad_ranges_are_refused(bad, msg):
    with pytest.raises(ValueError, match=msg):
        Scan.from_ranges(bad)


def test_scan_arrays_are_read_only():
    s = Scan.from_ranges(np.ones(8))
    with pytest.raises(ValueError):
        s.ranges[0] = 2.0


def test_scan_refuses_angles_that_are_not_evenly_spaced_from_the_front():
    n = 12
    good = line_angles(n)
    Scan(angles=good + 2 * np.pi, ranges=np.ones(n), boundary=np.full(n, np.inf))  # the same lines, unwrapped
    for bad, where in ((np.roll(good, 1), "evenly spaced"), (-good, "counter-clockwise"),
                       (np.where(np.arange(n) == 5, good + 0.01, good), "line 5 is off by 0.01 rad")):
        with pytest.raises(ValueError, match=where):
            Scan(angles=bad, ranges=np.ones(n), boundary=np.full(n, np.inf))


def test_the_simulators_cast_scan_is_the_checked_scan():
    """Scan.cast takes the exact ray cast's arrays without the constructor's copy and checks: on
    the simulator's scans of real layouts (obstacles hit, boundary lines, nothing in range, a
    start inside a box) every field is the checked scan's."""
    from omnilab.geometry import Pose2
    from omnilab.runfile import RunConfig
    from omnilab.scan import shared_line_angles
    from omnilab.sim.field import exact_ranges

    rng = np.random.default_rng(7)
    for seed in range(4):
        layout = RunConfig().with_seed(seed).layout.build()
        centre = layout.corners()[0].mean(axis=0)
        poses = [Pose2(float(x), float(y), float(t)) for x, y, t in
                 zip(rng.uniform(-2.5, 2.5, 20), rng.uniform(-1.6, 1.6, 20), rng.uniform(-4, 4, 20))]
        for pose in [*poses, Pose2(float(centre[0]), float(centre[1]), 0.3)]:
            for max_range in (0.5, 4.0):
                ranges, boundary = exact_ranges(layout, pose, shared_line_angles(120), max_range)
                checked = Scan(angles=shared_line_angles(120), ranges=ranges, boundary=boundary,
                               max_range=max_range, time=1.5)
                cast = Scan.cast(ranges.copy(), boundary.copy(), max_range, 1.5)
                for name in ("angles", "ranges", "boundary", "usable"):
                    assert np.array_equal(getattr(cast, name), getattr(checked, name))
                    assert not getattr(cast, name).flags.writeable
                assert (cast.max_range, cast.time, cast.hit_px, cast.boundary_px) == (max_range, 1.5, None, None)
    with pytest.raises(ValueError, match="max_range"):
        Scan.cast(np.ones(120), np.ones(120), 0.0, 0.0)
