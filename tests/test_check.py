"""The wiring check and the PWM fit against an emulated base whose wiring and motors are known."""

import numpy as np
import pytest

from omnilab.robot.base import BaseDriver, BaseParams
from omnilab.robot.check import fit_pwm, pwm_sweep, wheel_check
from omnilab.robot.clock import Clock
from omnilab.robot.emulator import ControllerParams, Emulator


def run_check(ctrl: ControllerParams, params: BaseParams | None = None):
    params = params or BaseParams()
    clock = Clock()
    with Emulator(params=ctrl, clock=clock) as em, BaseDriver(em.port, params, clock=clock,
                                                                handle_signals=False) as d:
        return wheel_check(d, speed=3.0, spin=0.4, pause=0.1)


def test_correct_wiring_passes() -> None:
    check = run_check(ControllerParams())
    assert check.ok and check.suggestion == {}, check.report()
    for w in check.wheels:
        assert w.ratio == pytest.approx(1.0, abs=0.05)
        others = np.delete(w.measured, w.wheel)
        assert np.abs(others).max() < 0.05
        assert w.body_measured == pytest.approx(w.body_expected, abs=0.01)


def test_reversed_encoder_and_swapped_encoder_cables_are_found() -> None:
    ctrl = ControllerParams(encoder_sign=(1, 1, -1), encoder_wiring=(1, 0, 2))
    check = run_check(ctrl)
    assert not check.ok
    verdicts = [w.verdict for w in check.wheels]
    assert verdicts == ["other wheel", "other wheel", "reversed"], check.report()
    assert check.suggestion["encoder_sign"] == (1, 1, -1)
    assert check.suggestion["encoder_order"] == (1, 0, 2)
    # with the suggested fix the check passes
    assert run_check(ctrl, BaseParams(**check.suggestion)).ok


def test_pwm_fit_recovers_the_motor_curve() -> None:
    # the emulator's motor: dead band 20 counts, then 25 rad/s at 512 -> 19.68 counts per rad/s
    ctrl = ControllerParams(pwm_deadband=20, max_wheel_speed=25.0)
    clock = Clock()
    with Emulator(params=ctrl, clock=clock) as em, BaseDriver(em.port, clock=clock, handle_signals=False) as d:
        fit = pwm_sweep(d, steps=(60, 150, 300), spin=0.4, pause=0.05)
    assert fit.scale == pytest.approx([492 / 25] * 3, rel=0.03)
    assert fit.offset == pytest.approx([20] * 3, abs=3)


def test_fit_pwm_by_hand() -> None:
    pwm = [10, 50, 100, 200]
    speed = np.array([[0.0], [2.0], [4.5], [9.5]])  # |pwm| = 10 + 20 speed above the dead band
    fit = fit_pwm(pwm, speed)
    assert fit.scale[0] == pytest.approx(20.0) and fit.offset[0] == pytest.approx(10.0)
    assert fit.residual[0] == pytest.approx(0.0, abs=1e-9)
