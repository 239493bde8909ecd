import numpy as np
import pymunk
from hypothesis import given
from hypothesis import strategies as st

from omnilab.geometry import (
    Pose2,
    box_corners,
    polygon_distance,
    ray_polygons,
    twist_motion,
    wrap_angle,
)

finite = st.floats(-10, 10, allow_nan=False)


@given(st.floats(-100, 100, allow_nan=False))
def test_wrap_angle_range_and_equivalence(a):
    w = wrap_angle(a)
    assert -np.pi <= w < np.pi
    assert np.isclose(np.cos(w), np.cos(a)) and np.isclose(np.sin(w), np.sin(a))


@given(finite, finite, st.floats(-7, 7), finite, finite)
def test_pose_round_trip(x, y, th, px, py):
    pose = Pose2(x, y, th)
    p = np.array([[px, py]])
    assert np.allclose(pose.to_local(pose.to_world(p)), p, atol=1e-9)


def test_ray_cast_matches_pymunk_segment_query():
    """Our vectorised ray cast against pymunk's own segment query on the same boxes."""
    rng = np.random.default_rng(3)
    centers = rng.uniform(-2, 2, (6, 2))
    yaw = rng.uniform(-1, 1, 6)
    polys = box_corners(centers, np.array([0.45, 0.45]), yaw)
    space = pymunk.Space()
    for poly in polys:
        space.add(pymunk.Poly(space.static_body, [tuple(p) for p in poly]))
    origin = np.array([0.05, -0.1])
    angles = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    dist, idx = ray_polygons(origin, angles, polys, max_range=6.0)
    for a, d in zip(angles, dist):
        end = origin + 6.0 * np.array([np.cos(a), np.sin(a)])
        hit = space.segment_query_first(tuple(origin), tuple(end), 0.0, pymunk.ShapeFilter())
        if hit is None:
            assert np.isinf(d)
        else:
            assert np.isclose(d, hit.alpha * 6.0, atol=1e-6)
    assert (idx >= 0).sum() == np.isfinite(dist).sum()


def test_polygon_distance_axis_aligned_closed_form():
    a = box_corners(np.array([0.0, 0.0]), np.array([1.0, 1.0]), np.array([0.0]))[0]
    b = box_corners(np.array([3.0, 4.0]), np.array([1.0, 1.0]), np.array([0.0]))[0]
    assert np.isclose(polygon_distance(a, b), np.hypot(2.0, 3.0))
    c = box_corners(np.array([0.5, 0.2]), np.array([1.0, 1.0]), np.array([0.3]))[0]
    assert polygon_distance(a, c) == 0.0


def test_twist_motion_quarter_circle_and_straight_line():
    """At 1 m/s turning pi/2 rad/s for 1 s the robot runs a quarter of a circle of radius 2/pi:
    it ends at (r, r), turned by pi/2. Without turning it moves straight."""
    r = 2.0 / np.pi
    assert np.allclose(twist_motion(1.0, 0.0, np.pi / 2, 1.0), (r, r, np.pi / 2))
    assert np.allclose(twist_motion(0.3, -0.4, 0.0, 2.0), (0.6, -0.8, 0.0))
