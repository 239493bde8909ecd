"""Kinematics of the three-wheel omnidirectional base: body velocity <-> wheel speeds.

Derivation (robot frame: x forward, y left, CCW positive). Wheel ``i`` touches the floor at
``p_i = R (cos a_i, sin a_i)``, ``a_i`` its mounting angle from the front and ``R`` the base
radius (centre to wheel contact). An omni wheel drives only along its rolling direction, which is
perpendicular to its radius: ``d_i = (-sin a_i, cos a_i)`` (positive = CCW about the centre);
its passive rollers let it slide freely along the radius. The floor velocity of the body point
``p_i`` for a body twist ``(vx, vy, omega)`` is ``v + omega x p_i = (vx - omega R sin a_i,
vy + omega R cos a_i)``. Projected on ``d_i``, this is the wheel's rim speed:

    r w_i = -sin(a_i) vx + cos(a_i) vy + R omega

so ``w = J v`` with ``J[i] = (-sin a_i, cos a_i, R) / r`` (the inverse kinematics, IK). For three
wheels at distinct angles ``J`` is a regular 3x3 matrix and the forward kinematics (FK) is
``v = J^-1 w``; for more wheels it is the least-squares pseudo-inverse.

Team's wheels at -60, 60 and 180 degrees: for pure forward motion ``vx = v`` the rear wheel does
not turn and the front wheels turn at ``-+ v sin(60 deg) / r = -+ v cos(30 deg) / r``.

The team's published code put 1 where ``sin(60 deg) = 0.866`` belongs, which made one axis about
15 % off (the team called it the lateral speed). In this frame (x forward) the factor sin(60 deg)
multiplies vx for the two front wheels, so :func:`team_ik_matrix` puts the 1 there; "lateral"
presumably reflects the team's own axis naming. That variant is kept for comparison only and is
not used.

Motor and encoder: each wheel is driven through a ``gear_ratio`` gearbox by a motor whose encoder
gives ``encoder_cpr`` counts per motor revolution, so one wheel revolution is
``gear_ratio * encoder_cpr`` counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from omnilab.params import Params, ParamsError, check_positive

Array = NDArray[np.float64]


@dataclass(frozen=True)
class OmniBase(Params):
    """Geometry and drive train of the omnidirectional base."""

    wheel_angles: tuple[float, ...] = (np.deg2rad(-60.0), np.deg2rad(60.0), np.deg2rad(180.0))  # rad, mounting angle of each wheel from the front, CCW
    wheel_radius: float = 0.0508  # m (team's 2-inch omni wheels)
    base_radius: float = 0.19  # m, centre to wheel contact (ASSUMPTION: not published; plausible for a 0.45 m base)
    gear_ratio: float = 26.0  # motor revolutions per wheel revolution
    encoder_cpr: int = 2000  # counts per motor revolution

    def __post_init__(self) -> None:
        object.__setattr__(self, "wheel_angles", tuple(float(a) for a in self.wheel_angles))
        if len(self.wheel_angles) < 3:
            raise ParamsError(f"wheel_angles needs at least 3 wheels, got {len(self.wheel_angles)}")
        if not np.all(np.isfinite(self.wheel_angles)):
            raise ParamsError(f"wheel_angles must be finite, got {self.wheel_angles}")
        check_positive("wheel_radius", self.wheel_radius)
        check_positive("base_radius", self.base_radius)
        check_positive("gear_ratio", self.gear_ratio)
        if isinstance(self.encoder_cpr, bool) or not isinstance(self.encoder_cpr, int) or self.encoder_cpr < 1:
            raise ParamsError(f"encoder_cpr must be a positive integer, got {self.encoder_cpr!r}")
        if np.linalg.matrix_rank(ik_matrix(self)) < 3:
            raise ParamsError(f"wheel_angles {self.wheel_angles} do not span the body velocities")

    @property
    def n_wheels(self) -> int:
        return len(self.wheel_angles)

    @property
    def counts_per_wheel_rev(self) -> float:
        """Encoder counts per wheel revolution."""
        return self.gear_ratio * self.encoder_cpr


def ik_matrix(base: OmniBase) -> Array:
    """(W, 3) inverse-kinematics matrix J: wheel speeds (rad/s) = J @ (vx m/s, vy m/s, omega rad/s)."""
    a = np.asarray(base.wheel_angles, dtype=float)
    return np.column_stack([-np.sin(a), np.cos(a), np.full(a.shape, base.base_radius)]) / base.wheel_radius


def fk_matrix(base: OmniBase) -> Array:
    """(3, W) forward-kinematics matrix: (pseudo-)inverse of :func:`ik_matrix`."""
    return np.linalg.pinv(ik_matrix(base))


def team_ik_matrix(base: OmniBase) -> Array:
    """The team's variant of J with 1 in place of |sin a_i| = sin(60 deg) (not faithful; for
    comparison only: that axis is 15 % off)."""
    j = ik_matrix(base) * base.wheel_radius
    s = j[:, 0]
    near = np.isclose(np.abs(s), np.sin(np.deg2rad(60.0)))
    j[:, 0] = np.where(near, np.sign(s), s)
    return j / base.wheel_radius


def _check_last3(name: str, a: Array, n: int) -> Array:
    a = np.asarray(a, dtype=float)
    if a.shape[-1:] != (n,):
        raise ValueError(f"{name} must have shape (..., {n}), got {a.shape}")
    return a


def body_to_wheels(base: OmniBase, v_robot: Array) -> Array:
    """Inverse kinematics: body velocities (..., 3) (vx m/s, vy m/s, omega rad/s, robot frame)
    -> wheel angular speeds (..., W) rad/s (positive = turning the body CCW)."""
    v = _check_last3("v_robot", v_robot, 3)
    return v @ ik_matrix(base).T


def wheels_to_body(base: OmniBase, w: Array) -> Array:
    """Forward kinematics: wheel angular speeds (..., W) rad/s -> body velocities (..., 3)
    (vx m/s, vy m/s, omega rad/s, robot frame); least squares for more than 3 wheels."""
    w = _check_last3("w", w, base.n_wheels)
    return w @ fk_matrix(base).T


def wheel_to_motor_rpm(base: OmniBase, w: Array) -> Array:
    """Wheel angular speed (rad/s) -> motor speed (rpm) through the gearbox."""
    return np.asarray(w, dtype=float) * base.gear_ratio * 60.0 / (2.0 * np.pi)


def motor_rpm_to_wheel(base: OmniBase, rpm: Array) -> Array:
    """Motor speed (rpm) -> wheel angular speed (rad/s)."""
    return np.asarray(rpm, dtype=float) * (2.0 * np.pi) / (60.0 * base.gear_ratio)


def wheel_angle_to_counts(base: OmniBase, angle: Array) -> NDArray[np.int64]:
    """Cumulative wheel angle (rad) -> cumulative encoder count (integer, floor: what a
    quadrature counter holds)."""
    return np.floor(np.asarray(angle, dtype=float) * base.counts_per_wheel_rev / (2.0 * np.pi)).astype(np.int64)


def counts_to_wheel_angle(base: OmniBase, counts: Array) -> Array:
    """Encoder counts -> wheel angle (rad)."""
    return np.asarray(counts, dtype=float) * (2.0 * np.pi) / base.counts_per_wheel_rev


def counts_per_period(base: OmniBase, w: Array, period: float) -> Array:
    """Encoder counts (real-valued) that wheel speeds ``w`` (rad/s) produce in ``period`` s."""
    return np.asarray(w, dtype=float) * period * base.counts_per_wheel_rev / (2.0 * np.pi)
