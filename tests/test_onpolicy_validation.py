"""CPO and PPO-Lagrangian refuse bad settings when they are built, and bad data at the step where it arrives."""

from __future__ import annotations

import math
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

NAN, INF = math.nan, math.inf

# Settings both algorithms take: (parameter, bad value).
COMMON = [
    ("n_steps", 0), ("n_steps", -3), ("n_steps", 16.0),
    ("batch_size", 0), ("batch_size", 8.5),
    ("gamma", 1.5), ("gamma", -0.1), ("gamma", NAN),
    ("gae_lambda", 2.0), ("gae_lambda", NAN),
    ("cost_gamma", 1.1), ("cost_gamma", NAN),
    ("cost_gae_lambda", -0.5), ("cost_gae_lambda", INF),
    ("learning_rate", 0.0), ("learning_rate", -1e-3), ("learning_rate", NAN), ("learning_rate", INF),
    ("vf_coef", -1.0), ("vf_coef", NAN),
    ("cost_vf_coef", -0.5), ("cost_vf_coef", NAN),
    ("max_grad_norm", 0.0), ("max_grad_norm", -0.5), ("max_grad_norm", NAN),
    ("cost_limit", -1.0), ("cost_limit", NAN), ("cost_limit", INF), ("cost_limit", "25"),
    ("expected_episode_length", 0), ("expected_episode_length", 2.5),
    ("stats_window_size", 0),
    ("normalize_advantage", "yes"), ("normalize_cost_advantage", None),
]
CPO_ONLY = [
    ("n_critic_epochs", 0),
    ("target_kl", 0.0), ("target_kl", -0.01), ("target_kl", NAN), ("target_kl", None),
    ("cg_iters", 0), ("cg_iters", 1.5),
    ("cg_damping", 0.0), ("cg_damping", -0.1), ("cg_damping", NAN),
    ("line_search_max_iter", 0),
    ("line_search_shrinking_factor", 0.0), ("line_search_shrinking_factor", 1.0),
    ("line_search_shrinking_factor", NAN),
]
PPO_ONLY = [
    ("n_epochs", 0), ("n_epochs", 2.0),
    ("batch_size", 1),  # advantage normalisation needs 2 samples per mini-batch
    ("clip_range", 0.0), ("clip_range", -0.2), ("clip_range", NAN),
    ("clip_range_vf", 0.0), ("clip_range_vf", -1.0), ("clip_range_vf", INF),
    ("ent_coef", -0.01), ("ent_coef", NAN),
    ("target_kl", 0.0), ("target_kl", NAN),
    ("sde_sample_freq", -2), ("use_sde", "no"),
    ("lagrange_method", "adam"),
]
# Multiplier settings, passed in lagrange_kwargs: (bad kwargs, the key the message must name).
LAGRANGE = [
    ({"lr": 0.0}, "lr"), ({"lr": NAN}, "lr"),
    ({"init_value": -1.0}, "init_value"), ({"init_value": NAN}, "init_value"),
    ({"pid_kp": NAN}, "pid_kp"), ({"pid_ki": -0.1}, "pid_ki"), ({"pid_kd": INF}, "pid_kd"),
    ({"upper_bound": NAN}, "upper_bound"),
    ({"pid_d_delay": 0}, "pid_d_delay"),
    ({"method": "pid"}, "lagrange_method"),
    ({"cost_limit": 3.0}, "cost_limit"),
    ({"lrr": 0.1}, "lrr"),
]

CASES = (
    [(CPO, name, value) for name, value in COMMON + CPO_ONLY]
    + [(PPOLagrangian, name, value) for name, value in COMMON + PPO_ONLY]
)


def _env() -> Any:
    return make_vec_env(ToyConstrainedEnv, n_envs=1)


@pytest.mark.parametrize(
    "cls, name, value", CASES, ids=[f"{c.__name__}-{n}-{v!r}" for c, n, v in CASES]
)
def test_constructor_refuses_bad_setting(cls: type, name: str, value: Any) -> None:
    kwargs = {"n_steps": 16, "batch_size": 16, name: value}
    with pytest.raises(ValueError, match=name):
        cls("MlpPolicy", _env(), **kwargs)


@pytest.mark.parametrize("bad, key", LAGRANGE, ids=[f"{k}-{v!r}" for v, k in LAGRANGE])
def test_constructor_refuses_bad_lagrange_kwargs(bad: dict[str, Any], key: str) -> None:
    with pytest.raises(ValueError, match=key):
        PPOLagrangian("MlpPolicy", _env(), n_steps=16, batch_size=16, lagrange_kwargs=bad)


def test_settings_at_their_bounds_and_schedules_are_accepted() -> None:
    env = _env()
    schedule = lambda progress: 1e-3 * progress  # noqa: E731
    model = PPOLagrangian(
        "MlpPolicy", env, n_steps=np.int64(16), batch_size=16, gamma=1.0, gae_lambda=0.0, cost_gamma=np.float32(0.5),
        ent_coef=0.0, vf_coef=0.0, cost_limit=0, learning_rate=schedule, clip_range=lambda _: 0.1,
        clip_range_vf=0.3, target_kl=0.05, lagrange_method="pid", lagrange_kwargs={"pid_kp": 0.0, "upper_bound": 2.0},
    )
    assert model.n_steps == 16 and model.cost_limit == 0.0 and model.cost_gamma == 0.5
    assert model.lr_schedule(0.5) == pytest.approx(5e-4)
    assert model.lagrange.method == "pid" and model.lagrange.upper_bound == 2.0
    cpo = CPO("MlpPolicy", env, n_steps=16, batch_size=16, gamma=0.0, cost_limit=0.0, expected_episode_length=1,
              learning_rate=schedule, line_search_max_iter=1)
    assert cpo.expected_episode_length == 1 and cpo.target_kl == 0.01


# ---------------------------------------------------------------------- bad data during training


class NonFiniteAt(gym.Wrapper):
    """Returns a NaN reward or a NaN ``info["cost"]`` at its ``k``-th step (1-based, counted over episodes)."""

    def __init__(self, env: gym.Env, k: int, which: str) -> None:
        super().__init__(env)
        self.k, self.which, self.steps = k, which, 0

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        if self.steps == self.k:
            if self.which == "reward":
                reward = math.nan
            else:
                info = {**info, "cost": math.nan}
        return obs, reward, terminated, truncated, info


def _finite(model: CPO | PPOLagrangian) -> bool:
    return all(bool(th.isfinite(p).all()) for p in model.policy.parameters())


@pytest.mark.parametrize("cls", [CPO, PPOLagrangian])
@pytest.mark.parametrize("which", ["reward", "cost"])
def test_non_finite_reward_or_cost_is_refused_at_its_step(cls: type, which: str) -> None:
    k = 12  # the second rollout of 8 steps per env
    env = DummyVecEnv([lambda: ToyConstrainedEnv(horizon=5),
                       lambda: NonFiniteAt(ToyConstrainedEnv(horizon=5), k, which)])
    model = cls("MlpPolicy", env, n_steps=8, batch_size=16, seed=0)
    before = th.nn.utils.parameters_to_vector(model.policy.parameters()).clone()
    with pytest.raises(ValueError, match=which) as error:
        model.learn(64)
    message = str(error.value)
    assert f"num_timesteps={2 * k}" in message and "env index 1" in message and cls.__name__ in message
    assert "nan" in message.lower()
    assert _finite(model)
    # the first rollout trained the policy, and nothing of step k reached the buffer
    assert not th.equal(before, th.nn.utils.parameters_to_vector(model.policy.parameters()))
    rb = model.rollout_buffer
    assert rb.pos == k - 8 - 1 and np.isfinite(rb.rewards).all() and np.isfinite(rb.costs).all()
    if cls is PPOLagrangian:
        assert math.isfinite(model.lagrange.value)


class SixTupleEnv(ToyConstrainedEnv):
    """A Safety-Gymnasium-style env: ``step`` returns ``(obs, reward, cost, terminated, truncated, info)``."""

    def step(self, action: Any) -> Any:  # type: ignore[override]
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, info["cost"], terminated, truncated, info


@pytest.mark.parametrize("cls", [CPO, PPOLagrangian])
def test_six_tuple_step_names_the_adapter(cls: type) -> None:
    model = cls("MlpPolicy", DummyVecEnv([SixTupleEnv]), n_steps=16, batch_size=16)
    with pytest.raises(ValueError, match=f"{cls.__name__}.*SafetyGymnasiumAdapter"):
        model.learn(16)
