"""The one command limiter: exact at the limit, never NaN, direction kept."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from omnilab.planning.base import STOP, VelocityLimits, limit_command

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
limit = st.floats(1e-3, 10.0, allow_nan=False)


@settings(max_examples=3000, deadline=None)
@given(finite, finite, finite, limit, limit)
def test_the_limited_command_never_exceeds_its_limits_in_floating_point(vx, vy, w, max_speed, max_omega):
    limits = VelocityLimits(max_speed=max_speed, max_omega=max_omega)
    c = limit_command(np.array([vx, vy, w]), limits)
    assert float(np.hypot(c.vx, c.vy)) <= max_speed  # exactly: not even one ulp over
    assert abs(c.omega) <= max_omega
    speed = math.hypot(vx, vy)
    if speed <= max_speed:
        assert (c.vx, c.vy) == (vx, vy)  # within the limit: untouched
    else:
        # Scaled onto the limit, direction kept (to rounding), not shortened beyond a few ulps.
        assert math.hypot(c.vx, c.vy) == pytest.approx(max_speed, rel=1e-12)
        assert math.isclose(math.atan2(c.vy, c.vx), math.atan2(vy, vx), abs_tol=1e-9)


def test_a_signed_zero_keeps_its_sign_at_the_limit():
    # Found by Hypothesis: (-343.5, -0.0) scaled onto 0.21 m/s lands one ulp above the limit and
    # needs a step towards zero; stepping -0.0 "towards 0.0" gave +0.0, and the direction
    # atan2(vy, vx) jumped from -pi to +pi.
    c = limit_command(np.array([-343.5, -0.0, 0.0]), VelocityLimits(max_speed=0.21))
    assert float(np.hypot(c.vx, c.vy)) <= 0.21
    assert math.copysign(1.0, c.vy) == -1.0
    assert math.atan2(c.vy, c.vx) == math.atan2(-0.0, -343.5)


def test_the_known_one_ulp_case_is_held_at_the_limit():
    # 0.3 m/s along (1, 1) scaled to 0.25 m/s: the scaled components' norm rounds to
    # 0.25000000000000006 before the fix; a search over such cases finds them quickly.
    limits = VelocityLimits(max_speed=0.25)
    over = []
    for a in np.linspace(0.0, 2 * np.pi, 20001):
        vx, vy = 0.4 * math.cos(a), 0.4 * math.sin(a)
        s = 0.25 / math.hypot(vx, vy)
        if float(np.hypot(vx * s, vy * s)) > 0.25:
            over.append((vx, vy))
    assert over, "the naive scaling should overshoot for some directions"
    for vx, vy in over:
        c = limit_command(np.array([vx, vy, 0.0]), limits)
        assert float(np.hypot(c.vx, c.vy)) <= 0.25


def test_non_finite_input_is_a_stop():
    limits = VelocityLimits()
    for bad in ([math.nan, 0, 0], [0, math.inf, 0], [0, 0, -math.inf]):
        assert limit_command(np.array(bad, dtype=float), limits) == STOP
