"""Tests of the velocity-constrained MuJoCo tasks."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

import sb3_cdcem.envs  # noqa: F401  (registers the ids)
from sb3_cdcem.envs.velocity import (
    PLANAR_ROBOTS,
    VELOCITY_THRESHOLDS,
    VelocityCostWrapper,
    make_velocity_env,
)

IDS = {
    "HalfCheetah": "SafeHalfCheetahVelocity-v1",
    "Hopper": "SafeHopperVelocity-v1",
    "Swimmer": "SafeSwimmerVelocity-v1",
    "Walker2d": "SafeWalker2dVelocity-v1",
    "Ant": "SafeAntVelocity-v1",
    "Humanoid": "SafeHumanoidVelocity-v1",
}


class ScriptedVelocityEnv(gymnasium.Env):
    """Reports the velocity given as the action in its info (or in data.qvel when ``in_info`` is False)."""

    def __init__(self, in_info: bool = True) -> None:
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-10.0, 10.0, (2,), np.float32)
        self.in_info = in_info
        self.data = type("Data", (), {"qvel": np.zeros(2)})()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action: np.ndarray):
        info: dict[str, Any] = {}
        if self.in_info:
            info = {"x_velocity": float(action[0]), "y_velocity": float(action[1])}
        else:
            self.data.qvel[:] = action
        return np.zeros(1, np.float32), 0.0, False, False, info


@pytest.mark.parametrize("in_info", [True, False])
def test_cost_switches_at_threshold_forward(in_info: bool):
    thr = VELOCITY_THRESHOLDS["HalfCheetah"]
    env = VelocityCostWrapper(ScriptedVelocityEnv(in_info), thr)
    env.reset(seed=0)
    costs = [env.step(np.array([v, 5.0]))[4]["cost"] for v in (thr - 1e-6, thr, thr + 1e-6, -2 * thr)]
    assert costs == [0.0, 0.0, 1.0, 0.0]  # strictly above the threshold; backwards speed is not constrained


def test_cost_switches_at_threshold_planar():
    thr = VELOCITY_THRESHOLDS["Ant"]
    env = VelocityCostWrapper(ScriptedVelocityEnv(), thr, planar=True)
    env.reset(seed=0)
    below = thr / np.sqrt(2) - 1e-6
    above = thr / np.sqrt(2) + 1e-6
    infos = [env.step(np.array([a, -a]))[4] for a in (below, above)]
    assert [i["cost"] for i in infos] == [0.0, 1.0]
    assert infos[1]["velocity_for_cost"] == pytest.approx(np.sqrt(2) * above)
    assert isinstance(infos[0]["cost"], float)


def test_missing_velocity_and_bad_arguments_raise():
    class NoVelocity(ScriptedVelocityEnv):
        def step(self, action: np.ndarray):
            return np.zeros(1, np.float32), 0.0, False, False, {}

    env = NoVelocity()
    del env.data
    wrapped = VelocityCostWrapper(env, 1.0)
    wrapped.reset(seed=0)
    with pytest.raises(ValueError, match="x_velocity"):
        wrapped.step(np.zeros(2))
    with pytest.raises(ValueError, match="threshold"):
        VelocityCostWrapper(ScriptedVelocityEnv(), -1.0)
    with pytest.raises(ValueError, match="velocity tasks exist"):
        make_velocity_env("Pusher-v5")


@pytest.mark.parametrize("robot", sorted(IDS))
def test_registered_envs_cost_matches_info_velocity(robot: str):
    env = gymnasium.make(IDS[robot])
    wrapper = env.get_wrapper_attr("threshold"), env.get_wrapper_attr("planar")
    assert wrapper == (VELOCITY_THRESHOLDS[robot], robot in PLANAR_ROBOTS)
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(30):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        vx, vy = info["x_velocity"], info.get("y_velocity", 0.0)
        speed = np.hypot(vx, vy) if robot in PLANAR_ROBOTS else vx
        assert info["cost"] == float(speed > VELOCITY_THRESHOLDS[robot])
        if terminated or truncated:
            env.reset()


def test_fast_half_cheetah_gets_cost():
    """A scripted gait-free push: a cheetah pushed forward by setting its root velocity exceeds the limit."""
    env = make_velocity_env("HalfCheetah-v5")
    env.reset(seed=0)
    data = env.unwrapped.data
    data.qvel[0] = 6.0  # root slide x velocity
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape))
    assert info["x_velocity"] > VELOCITY_THRESHOLDS["HalfCheetah"] and info["cost"] == 1.0
