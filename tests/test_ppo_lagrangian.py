"""PPO-Lagrangian and the shared on-policy pieces: cost buffer, episodic-cost tracking, multiplier, learning."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from constrained_toy import ToyConstrainedEnv
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from sb3_cdcem.common.on_policy.buffers import discounted_gae
from sb3_cdcem.cpo import CPO
from sb3_cdcem.ppo_lagrangian import PPOLagrangian


def _collect(model: PPOLagrangian | CPO) -> None:
    model._setup_learn(total_timesteps=model.n_steps * model.n_envs)
    from stable_baselines3.common.callbacks import BaseCallback

    class _Noop(BaseCallback):
        def _on_step(self) -> bool:
            return True

    cb = _Noop()
    cb.init_callback(model)
    assert model.collect_rollouts(model.env, cb, model.rollout_buffer, model.n_steps)


def test_discounted_gae_matches_hand_recursion() -> None:
    rewards = np.array([[1.0], [0.0], [2.0]], dtype=np.float32)
    values = np.array([[0.5], [0.2], [0.1]], dtype=np.float32)
    starts = np.array([[1.0], [0.0], [1.0]], dtype=np.float32)  # a new episode starts at step 2
    adv = discounted_gae(rewards, values, starts, np.array([0.3]), np.array([False]), 0.9, 0.8)
    a2 = 2.0 + 0.9 * 0.3 - 0.1
    a1 = 0.0 - 0.2  # next step starts a new episode: no bootstrap
    a0 = (1.0 + 0.9 * 0.2 - 0.5) + 0.9 * 0.8 * a1
    np.testing.assert_allclose(adv[:, 0], [a0, a1, a2], rtol=1e-6)


@pytest.mark.parametrize("n_envs", [1, 2])
def test_episode_costs_and_truncation_bootstrap(n_envs: int) -> None:
    horizon = 5
    env = make_vec_env(ToyConstrainedEnv, n_envs=n_envs, env_kwargs={"horizon": horizon, "discrete": True})
    model = PPOLagrangian("MlpPolicy", env, n_steps=2 * horizon, batch_size=n_envs * horizon, seed=1,
                          cost_gamma=0.9)
    _collect(model)
    rb = model.rollout_buffer
    actions = rb.actions[:, :, 0]  # T x N
    raw_costs = (actions == 2).astype(np.float32)
    expected_episode_costs = raw_costs.reshape(2, horizon, n_envs).sum(axis=1)  # episode x env
    assert sorted(model.ep_cost_buffer) == sorted(expected_episode_costs.flatten().tolist())
    assert model.rollout_episode_cost() == pytest.approx(expected_episode_costs.mean())
    # non-truncated steps store the raw cost; the truncated (last) step adds gamma_c * V_c(terminal obs)
    not_last = np.ones(2 * horizon, dtype=bool)
    not_last[[horizon - 1, 2 * horizon - 1]] = False
    np.testing.assert_array_equal(rb.costs[not_last], raw_costs[not_last])
    for step in (horizon - 1, 2 * horizon - 1):
        terminal_obs = np.stack([np.array([1.0, 0.5 * a], dtype=np.float32) for a in actions[step]])
        with th.no_grad():
            v_c = model.policy.predict_cost_values(th.as_tensor(terminal_obs)).flatten().numpy()
        np.testing.assert_allclose(rb.costs[step], raw_costs[step] + 0.9 * v_c, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(rb.cost_returns, rb.cost_advantages + rb.cost_values, rtol=1e-6)


def test_fallback_episode_cost_without_finished_episode() -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=1, env_kwargs={"horizon": 1000, "discrete": True})
    model = PPOLagrangian("MlpPolicy", env, n_steps=16, batch_size=16, seed=0, expected_episode_length=1000)
    _collect(model)
    assert len(model.ep_cost_buffer) == 0
    step_mean = float((model.rollout_buffer.actions == 2).mean())
    assert model.rollout_episode_cost() == pytest.approx(step_mean * 1000)


@pytest.mark.parametrize("method", ["gradient", "pid"])
def test_multiplier_follows_rollout_cost(method: str) -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=2, env_kwargs={"horizon": 10, "discrete": True})
    model = PPOLagrangian("MlpPolicy", env, n_steps=20, batch_size=20, n_epochs=1, seed=0, cost_limit=0.0,
                          lagrange_method=method)
    model.learn(120)  # a random policy costs > 0 per episode: the multiplier must rise
    assert model.lagrange.value > 0.05
    assert model.logger.name_to_value["train/lagrange_multiplier"] == pytest.approx(model.lagrange.value)


@pytest.mark.parametrize("n_envs, discrete", [(1, False), (2, False), (2, True)])
def test_learning_smoke_and_logged_keys(n_envs: int, discrete: bool, tmp_path) -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=n_envs, env_kwargs={"discrete": discrete})
    model = PPOLagrangian("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=2, cost_limit=3.0, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(300)
    assert model.num_timesteps >= 300
    logged = set(model.logger.name_to_value) | set((tmp_path / "progress.csv").read_text().splitlines()[0].split(","))
    for key in ("rollout/ep_cost_mean", "rollout/ep_rew_mean", "train/lagrange_multiplier",
                "train/cost_value_loss", "train/cost_advantage_mean"):
        assert key in logged, key
    assert len(model.ep_cost_buffer) > 0


@pytest.mark.slow
def test_ppo_lagrangian_meets_the_constraint() -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=4, env_kwargs={"horizon": 20}, seed=0)
    model = PPOLagrangian("MlpPolicy", env, n_steps=128, batch_size=128, cost_limit=2.0, seed=0,
                          lagrange_kwargs={"lr": 0.1})
    model.learn(60_000)
    assert np.mean(list(model.ep_cost_buffer)[-40:]) <= 4.0
