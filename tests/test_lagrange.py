"""The Lagrange multiplier: both update rules rise above the limit and fall back to 0 below it; state round trip."""

from __future__ import annotations

import pytest

from sb3_cdcem.common.on_policy.lagrange import LagrangeMultiplier


@pytest.mark.parametrize("method", ["gradient", "pid"])
def test_multiplier_rises_above_limit_then_returns_to_zero(method: str) -> None:
    lag = LagrangeMultiplier(cost_limit=25.0, method=method)
    values = [lag.update(60.0) for _ in range(30)]
    assert all(b > a for a, b in zip(values, values[1:])), values
    assert values[-1] > 0.5
    for _ in range(300):
        lag.update(5.0)
    assert lag.value == 0.0
    # and it stays at the bound
    assert lag.update(5.0) == 0.0


def test_gradient_rule_defaults_and_upper_bound() -> None:
    lag = LagrangeMultiplier(cost_limit=10.0)
    assert lag.value == pytest.approx(0.001)
    first = lag.update(20.0)
    assert first == pytest.approx(0.001 + 0.035, rel=1e-4)  # Adam's first step has size lr
    bounded = LagrangeMultiplier(cost_limit=10.0, upper_bound=0.1)
    for _ in range(50):
        bounded.update(100.0)
    assert bounded.value == pytest.approx(0.1)


def test_pid_rule_matches_hand_computation() -> None:
    lag = LagrangeMultiplier(cost_limit=10.0, method="pid", pid_kp=0.1, pid_ki=0.01, pid_kd=0.01)
    # step 1: e=5, I=5, derivative 0 (first cost is its own history)
    assert lag.update(15.0) == pytest.approx(0.1 * 5 + 0.01 * 5)
    # step 2: e=10, I=15, derivative 20-15=5
    assert lag.update(20.0) == pytest.approx(0.1 * 10 + 0.01 * 15 + 0.01 * 5)
    # step 3: e=-2, I=13, derivative (8-20)_+=0
    assert lag.update(8.0) == pytest.approx(max(0.0, -0.2 + 0.13))


@pytest.mark.parametrize("method", ["gradient", "pid"])
def test_state_dict_round_trip(method: str) -> None:
    a = LagrangeMultiplier(cost_limit=5.0, method=method, pid_d_delay=3)
    for cost in (9.0, 12.0, 7.0):
        a.update(cost)
    b = LagrangeMultiplier(cost_limit=5.0, method=method, pid_d_delay=3)
    b.load_state_dict(a.state_dict())
    assert b.value == a.value
    for cost in (11.0, 3.0, 8.0):
        assert b.update(cost) == pytest.approx(a.update(cost))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"cost_limit": -1.0}, "cost_limit"),
        ({"cost_limit": float("nan")}, "cost_limit"),
        ({"cost_limit": 1.0, "method": "foo"}, "method"),
        ({"cost_limit": 1.0, "lr": 0.0}, "lr"),
        ({"cost_limit": 1.0, "lr": float("nan")}, "lr"),
        ({"cost_limit": 1.0, "init_value": -0.1}, "init_value"),
        ({"cost_limit": 1.0, "pid_kp": -1.0}, "pid_kp"),
        ({"cost_limit": 1.0, "pid_ki": float("nan")}, "pid_ki"),
        ({"cost_limit": 1.0, "pid_kd": float("inf")}, "pid_kd"),
        ({"cost_limit": 1.0, "upper_bound": 0.0001}, "upper_bound"),
        ({"cost_limit": 1.0, "pid_delta_p_ema_alpha": 1.0}, "pid_delta_p_ema_alpha"),
        ({"cost_limit": 1.0, "pid_d_delay": 0}, "pid_d_delay"),
    ],
)
def test_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        LagrangeMultiplier(**kwargs)
