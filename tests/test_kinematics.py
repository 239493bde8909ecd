"""Kinematics of the omni base against independent answers: a numerical Jacobian of the rigid
body's wheel contact points, hand-worked cases, and round trips."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from omnilab.geometry import rot2
from omnilab.params import ParamsError
from omnilab.robot.kinematics import (
    OmniBase,
    body_to_wheels,
    counts_per_period,
    counts_to_wheel_angle,
    ik_matrix,
    motor_rpm_to_wheel,
    team_ik_matrix,
    wheel_angle_to_counts,
    wheel_to_motor_rpm,
    wheels_to_body,
)

BASE = OmniBase()
speeds = st.floats(-2.0, 2.0, allow_nan=False)
twists = st.tuples(speeds, speeds, st.floats(-6.0, 6.0, allow_nan=False)).map(np.array)


def numerical_jacobian(base: OmniBase, eps: float = 1e-6) -> np.ndarray:
    """(W, 3) d(wheel angle)/d(body displacement), by central differences of the floor
    displacement of each wheel's contact point under a small rigid motion of the body, projected
    on the wheel's rolling direction (its radius turned by +90 degrees)."""
    a = np.asarray(base.wheel_angles)
    contact = base.base_radius * np.column_stack([np.cos(a), np.sin(a)])  # (W, 2) body frame
    rolling = contact @ rot2(np.pi / 2).T / base.base_radius  # (W, 2) unit vectors
    jac = np.zeros((len(a), 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = eps

        def moved(s: float, e=e) -> np.ndarray:
            return contact @ rot2(s * e[2]).T + s * e[:2]

        disp = (moved(1.0) - moved(-1.0)) / (2 * eps)  # (W, 2) floor velocity per unit twist
        jac[:, j] = np.sum(disp * rolling, axis=1) / base.wheel_radius
    return jac


def test_matrix_matches_numerical_jacobian() -> None:
    np.testing.assert_allclose(ik_matrix(BASE), numerical_jacobian(BASE), atol=1e-6)


@given(st.integers(3, 5), st.floats(-np.pi, np.pi), st.lists(st.floats(-0.3, 0.3), min_size=5, max_size=5),
       st.floats(0.05, 0.4), st.floats(0.02, 0.1))
def test_matrix_matches_numerical_jacobian_any_geometry(n, offset, jitter, radius, wheel) -> None:
    """Any wheel count and placement spread around the base (near-regular, jittered)."""
    a = offset + np.arange(n) * 2 * np.pi / n + np.asarray(jitter[:n])
    base = OmniBase(tuple(a), wheel, radius)
    np.testing.assert_allclose(ik_matrix(base), numerical_jacobian(base), atol=1e-5)


def test_team_matrix_disagrees_with_the_jacobian_by_15_percent() -> None:
    """The team's IK (1 in place of sin 60) is not the geometry: its forward column is 1/0.866
    = 1.155 times the numerical Jacobian's, ours agrees."""
    num = numerical_jacobian(BASE)
    team = team_ik_matrix(BASE)
    assert not np.allclose(team, num, atol=1e-3)
    ratio = team[:2, 0] / num[:2, 0]
    np.testing.assert_allclose(ratio, 1 / np.sin(np.deg2rad(60)), rtol=1e-9)
    # What the robot does when driven by the team's IK: the true forward kinematics of the
    # commanded wheel speeds gives 15 % more speed than asked along that axis.
    v = np.array([0.25, 0.0, 0.0])
    achieved = np.linalg.solve(num, team @ v)
    assert achieved[0] == pytest.approx(0.25 / 0.866, rel=1e-3)
    np.testing.assert_allclose(np.linalg.solve(num, ik_matrix(BASE) @ v), v, atol=1e-9)


def test_pure_forward_motion_by_hand() -> None:
    v, r = 0.25, BASE.wheel_radius
    w = body_to_wheels(BASE, np.array([v, 0.0, 0.0]))
    assert w[2] == pytest.approx(0.0, abs=1e-12)  # the wheel at 180 deg does not turn
    cos30 = np.cos(np.deg2rad(30))
    np.testing.assert_allclose(w[:2], [v * cos30 / r, -v * cos30 / r], rtol=1e-12)


def test_pure_lateral_and_rotation_by_hand() -> None:
    r, big_r = BASE.wheel_radius, BASE.base_radius
    w = body_to_wheels(BASE, np.array([0.0, 0.3, 0.0]))
    np.testing.assert_allclose(w, [0.15 / r, 0.15 / r, -0.3 / r], atol=1e-12)  # cos 60 = 0.5
    w = body_to_wheels(BASE, np.array([0.0, 0.0, 2.0]))
    np.testing.assert_allclose(w, np.full(3, 2.0 * big_r / r), rtol=1e-12)


@given(twists)
def test_forward_inverts_inverse(v) -> None:
    np.testing.assert_allclose(wheels_to_body(BASE, body_to_wheels(BASE, v)), v, atol=1e-9)


@given(st.tuples(*(st.floats(-50, 50, allow_nan=False),) * 3).map(np.array))
def test_inverse_inverts_forward(w) -> None:
    np.testing.assert_allclose(body_to_wheels(BASE, wheels_to_body(BASE, w)), w, atol=1e-8)


def test_vectorised_over_leading_axes() -> None:
    v = np.random.default_rng(0).normal(size=(4, 5, 3))
    w = body_to_wheels(BASE, v)
    assert w.shape == (4, 5, 3)
    np.testing.assert_allclose(w[2, 3], body_to_wheels(BASE, v[2, 3]))


def test_four_wheels_least_squares() -> None:
    base = OmniBase(tuple(np.deg2rad([45, 135, -135, -45])))
    v = np.array([0.2, -0.1, 0.7])
    np.testing.assert_allclose(wheels_to_body(base, body_to_wheels(base, v)), v, atol=1e-12)


def test_encoder_and_motor_conversions() -> None:
    # one wheel revolution = gear_ratio x encoder_cpr = 52000 counts
    assert int(wheel_angle_to_counts(BASE, 2 * np.pi)) == 52000
    assert counts_to_wheel_angle(BASE, 52000) == pytest.approx(2 * np.pi)
    # one wheel revolution per second = 26 motor revolutions per second = 1560 rpm
    assert wheel_to_motor_rpm(BASE, 2 * np.pi) == pytest.approx(1560.0)
    assert motor_rpm_to_wheel(BASE, 1560.0) == pytest.approx(2 * np.pi)
    # 0.25 m/s rim speed for 0.1 s = 0.025 m = 0.025 / (2 pi r) rev
    expected = 0.025 / (2 * np.pi * 0.0508) * 52000
    assert counts_per_period(BASE, 0.25 / 0.0508, 0.1) == pytest.approx(expected)


def test_bad_parameters_are_named() -> None:
    with pytest.raises(ParamsError, match="wheel_radius"):
        OmniBase(wheel_radius=0.0)
    with pytest.raises(ParamsError, match="wheel_angles"):
        OmniBase(wheel_angles=(0.0, 0.0, 0.0))
    with pytest.raises(ParamsError, match="wheel_angles"):
        OmniBase(wheel_angles=(0.0, 1.0))
    with pytest.raises(ParamsError, match="encoder_cpr"):
        OmniBase(encoder_cpr=0)
    with pytest.raises(ValueError, match="v_robot"):
        body_to_wheels(BASE, np.zeros(2))


def test_yaml_round_trip(tmp_path) -> None:
    path = BASE.save(tmp_path / "base.yaml")
    assert OmniBase.load(path) == BASE
