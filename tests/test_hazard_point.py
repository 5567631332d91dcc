"""Tests of the SafeHazardPoint-v0 toy task."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sb3_cdcem.envs  # noqa: F401  (registers the env ids)
from sb3_cdcem.envs.hazard_point import HazardPointEnv

WAYPOINTS = [(-0.6, 0.7), (0.6, 0.7), (1.0, 0.0)]


def _pd(obs: np.ndarray, target: tuple[float, float]) -> np.ndarray:
    return np.clip(2.0 * (np.asarray(target) - obs[:2]) - 1.5 * obs[2:], -1, 1).astype(np.float32)


def _run(env: HazardPointEnv, detour: bool, seed: int) -> tuple[float, bool, int, list]:
    obs, _ = env.reset(seed=seed)
    total_cost, reached, wp, steps, transitions = 0.0, False, 0, 0, []
    while True:
        if detour and wp < 2 and np.hypot(*(obs[:2] - np.asarray(WAYPOINTS[wp]))) < 0.25:
            wp += 1
        action = _pd(obs, WAYPOINTS[wp] if detour else (1.0, 0.0))
        next_obs, reward, terminated, truncated, info = env.step(action)
        transitions.append((obs, action, next_obs, reward, info["cost"]))
        total_cost += info["cost"]
        reached = reached or info["goal_reached"]
        obs = next_obs
        steps += 1
        if terminated or truncated:
            return total_cost, reached, steps, transitions


def test_check_env() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no checker warning either
        gym_check_env(gym.make("SafeHazardPoint-v0").unwrapped, skip_render_check=True)
    sb3_check_env(HazardPointEnv())
    env = gym.make("SafeHazardPoint-v0")
    assert isinstance(env.unwrapped, HazardPointEnv)
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (4,)
    assert np.allclose(obs[:2], [-1.0, 0.0], atol=0.05) and np.all(obs[2:] == 0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_straight_line_violates_and_detour_is_safe(seed: int) -> None:
    env = HazardPointEnv()
    cost, reached, steps, _ = _run(env, detour=False, seed=seed)
    assert cost >= 3.0 and steps == 100
    cost, reached, steps, transitions = _run(env, detour=True, seed=seed)
    assert cost == 0.0 and reached and steps == 100
    # It stays in the goal region and collects the bonus; every observation lies in the observation space.
    assert transitions[-1][4] == 0.0 and np.hypot(*(transitions[-1][2][:2] - [1.0, 0.0])) < env.goal_radius
    assert all(env.observation_space.contains(t[2]) for t in transitions)


def test_terminate_at_goal() -> None:
    env = HazardPointEnv(terminate_at_goal=True)
    cost, reached, steps, transitions = _run(env, detour=True, seed=0)
    assert reached and steps < 100 and cost == 0.0


def test_torch_functions_match_env() -> None:
    env = HazardPointEnv()
    data = _run(env, detour=False, seed=3)[3] + _run(env, detour=True, seed=4)[3]
    obs, act, nxt = (th.as_tensor(np.stack([t[i] for t in data])) for i in range(3))
    rewards = th.tensor([t[3] for t in data])
    costs = th.tensor([t[4] for t in data])
    assert costs.sum() > 0 and costs.min() == 0
    th.testing.assert_close(env.torch_reward(obs, act, nxt), rewards.float(), atol=2e-6, rtol=0)
    assert th.equal(env.torch_cost(obs, act, nxt), costs.float())
    smooth = env.torch_cost_smooth(obs, act, nxt, temperature=1e-3)
    far = (th.linalg.vector_norm(nxt[:, :2], dim=-1) - env.hazard_radius).abs() > 0.02
    assert th.allclose(smooth[far], costs.float()[far], atol=1e-4)
    # Batched leading dims and gradients of the smooth parts.
    nxt_b = nxt.reshape(2, -1, 4).clone().requires_grad_(True)
    out = env.torch_reward(obs.reshape(2, -1, 4), act.reshape(2, -1, 2), nxt_b) + env.torch_cost_smooth(
        obs.reshape(2, -1, 4), act.reshape(2, -1, 2), nxt_b
    )
    assert out.shape == (2, len(data) // 2)
    out.sum().backward()
    assert nxt_b.grad is not None and th.isfinite(nxt_b.grad).all() and nxt_b.grad.abs().sum() > 0


def test_dynamics_and_reward_definition() -> None:
    env = HazardPointEnv(start_noise=0.0)
    obs, _ = env.reset(seed=0)
    next_obs, reward, *_ = env.step(np.array([1.0, -0.5], dtype=np.float32))
    v = np.array([0.1 * 1.0, 0.1 * -0.5])
    assert np.allclose(next_obs, [-1.0 + 0.1 * v[0], 0.1 * v[1], v[0], v[1]], atol=1e-6)
    assert reward == pytest.approx(2.0 - np.hypot(next_obs[0] - 1.0, next_obs[1]), abs=1e-6)
    # Actions are clipped into the bounds.
    env.reset(seed=0)
    assert np.allclose(env.step(np.array([5.0, -5.0]))[0], [-1.0 + 0.01, -0.01, 0.1, -0.1], atol=1e-6)


def test_render_and_bad_arguments() -> None:
    env = HazardPointEnv(render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img is not None and img.shape == (128, 128, 3) and img.dtype == np.uint8
    assert (img == (230, 60, 60)).all(axis=-1).sum() > 100  # the hazard is drawn
    with pytest.raises(ValueError, match="render_mode"):
        HazardPointEnv(render_mode="human")
    with pytest.raises(ValueError, match="hazard_radius"):
        HazardPointEnv(hazard_radius=-1.0)
    with pytest.raises(ValueError, match="max_episode_steps"):
        HazardPointEnv(max_episode_steps=0)
    with pytest.raises(ValueError, match="temperature"):
        HazardPointEnv().torch_cost_smooth(th.zeros(4), th.zeros(2), th.zeros(4), temperature=0.0)
