"""Resuming CPO and PPO-Lagrangian: unfinished episodes do not leak across env resets; load without an env."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from constrained_toy import ToyConstrainedEnv
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_cdcem.cpo import CPO
from sb3_cdcem.ppo_lagrangian import PPOLagrangian

HORIZON, N_STEPS = 10, 16  # a rollout of 16 steps ends 6 steps into the second episode


class CostCounter(gym.Wrapper):
    """Cost ``1 + t / 10`` at the ``t``-th step of an episode; records what each finished episode accumulated.

    A reset restarts the count, as it restarts the episode.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.t, self.running = 0, 0.0
        self.finished: list[float] = []

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self.t, self.running = 0, 0.0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        cost = 1.0 + self.t / 10
        self.t += 1
        self.running += cost
        if terminated or truncated:
            self.finished.append(self.running)
        return obs, reward, terminated, truncated, {**info, "cost": cost}


def _model(cls: type, env: DummyVecEnv) -> CPO | PPOLagrangian:
    return cls("MlpPolicy", env, n_steps=N_STEPS, batch_size=N_STEPS, seed=0, cost_limit=5.0)


@pytest.mark.parametrize("cls", [CPO, PPOLagrangian])
@pytest.mark.parametrize("resume", ["learn_again", "set_env", "load", "continue"])
def test_unfinished_episode_cost_does_not_leak_across_reset(cls: type, resume: str, tmp_path: Path) -> None:
    env = DummyVecEnv([lambda: CostCounter(ToyConstrainedEnv(horizon=HORIZON))])
    counter = env.envs[0]
    assert isinstance(counter, CostCounter)
    model = _model(cls, env)
    model.learn(N_STEPS)  # one rollout: ends mid-episode
    assert counter.t == N_STEPS - HORIZON
    if resume == "learn_again":  # reset_num_timesteps=True resets the env
        model.learn(N_STEPS)
    elif resume == "set_env":
        model.set_env(env)
        model.learn(N_STEPS, reset_num_timesteps=False)
    elif resume == "load":
        model.save(tmp_path / "model.zip")
        model = cls.load(tmp_path / "model.zip", env=env)
        model.learn(N_STEPS, reset_num_timesteps=False)
    else:  # no reset: the unfinished episode goes on and its cost with it
        model.learn(N_STEPS, reset_num_timesteps=False)
    # Each recorded cost is what its episode accumulated; the episode cut by a reset is not recorded at all.
    full_episode = sum(1.0 + t / 10 for t in range(HORIZON))
    assert len(counter.finished) >= 2
    np.testing.assert_allclose(counter.finished, full_episode, rtol=1e-6)
    np.testing.assert_allclose(list(model.ep_cost_buffer), counter.finished, rtol=1e-6)
    assert model.rollout_episode_cost() == pytest.approx(full_episode)

@pytest.mark.parametrize("cls", [CPO, PPOLagrangian])
def test_load_without_env_predicts_like_the_original(cls: type, tmp_path: Path) -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=2, env_kwargs={"horizon": HORIZON})
    model = _model(cls, env)
    model.learn(2 * N_STEPS)
    model.save(tmp_path / "model.zip")
    loaded = cls.load(tmp_path / "model.zip")  # the rl-zoo3 enjoy / huggingface_sb3 pattern
    assert loaded.env is None
    obs = np.random.default_rng(0).uniform(-1, 1, size=(16, 2)).astype(np.float32)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    with th.no_grad():
        np.testing.assert_array_equal(loaded.policy.predict_cost_values(th.as_tensor(obs)).numpy(),
                                      model.policy.predict_cost_values(th.as_tensor(obs)).numpy())
    assert loaded.cost_limit == 5.0
    # an env can be attached later and training goes on
    loaded.set_env(env)
    loaded.learn(2 * N_STEPS)
    assert loaded.num_timesteps == 2 * N_STEPS
