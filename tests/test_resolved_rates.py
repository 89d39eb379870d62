"""The straight motions' joint rates: a twist within the joints' position and speed
limits."""

import numpy as np
import pytest

from ramo_drake.control.resolved_rates import joint_rates

PERIOD = 0.01


@pytest.fixture
def arm():
    """A redundant arm's Jacobian (6 x 7, full rank with any one column taken out),
    joints mid-range with wide limits, and its speed limits."""
    rng = np.random.default_rng(3)
    J = rng.normal(size=(6, 7))
    q = np.zeros(7)
    return J, q, np.full(7, -2.0), np.full(7, 2.0), np.full(7, 1.5)


def test_away_from_the_limits_the_rates_make_the_twist(arm):
    J, q, lower, upper, v_upper = arm
    twist = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.05])
    rates = joint_rates(J, twist, q, lower, upper, v_upper, PERIOD)
    np.testing.assert_allclose(rates.twist, twist, atol=1e-9)
    assert rates.clamped == ()


def test_a_joint_at_its_limit_is_held_there_and_the_others_make_the_twist(arm):
    J, q, lower, upper, v_upper = arm
    twist = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.05])
    free = joint_rates(J, twist, q, lower, upper, v_upper, PERIOD).qdot
    joint = int(np.argmax(np.abs(free)))
    # That joint a tenth of a step's travel from the limit it moves towards.
    q = q.copy()
    q[joint] = (upper if free[joint] > 0 else lower)[joint] - 0.1 * PERIOD * free[joint]
    rates = joint_rates(J, twist, q, lower, upper, v_upper, PERIOD)
    assert rates.clamped == (joint,)
    q_next = q + PERIOD * rates.qdot
    assert lower[joint] - 1e-12 <= q_next[joint] <= upper[joint] + 1e-12
    np.testing.assert_allclose(rates.twist, twist, atol=1e-9)


def test_the_speed_limits_scale_the_rates_so_the_tool_keeps_its_direction(arm):
    J, q, lower, upper, v_upper = arm
    twist = np.array([0.0, 0.0, 0.0, 3.0, 0.0, 4.0])  # far faster than the joints allow
    rates = joint_rates(J, twist, q, lower, upper, v_upper * 1e3, PERIOD)
    assert np.max(np.abs(rates.qdot) / v_upper) > 1.0  # the limits matter below
    slow = joint_rates(J, twist, q, lower, upper, v_upper, PERIOD)
    assert np.max(np.abs(slow.qdot) / v_upper) == pytest.approx(1.0)
    direction = slow.twist / np.linalg.norm(slow.twist)
    np.testing.assert_allclose(direction, twist / np.linalg.norm(twist), atol=1e-9)
