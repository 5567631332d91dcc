"""Bad input to the MPC algorithms: a clear ValueError before any training."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from mpc_settings import TINY, TINY_CDCEM

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem import MPCCDCEM, MPCCEM


class _Env(gym.Env):
    def __init__(self, action_space=None, observation_space=None, cost=True, nan_at=None):
        self.action_space = action_space or spaces.Box(-1, 1, (2,), np.float32)
        self.observation_space = observation_space or spaces.Box(-10, 10, (3,), np.float32)
        self.cost, self.nan_at, self.t = cost, nan_at, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.observation_space.sample() * 0, {}

    def step(self, action):
        self.t += 1
        obs = np.zeros(self.observation_space.shape, np.float32)
        if self.nan_at is not None and self.t >= self.nan_at:
            obs[0] = np.nan
        info = {"cost": 0.0} if self.cost else {}
        return obs, 0.0, False, self.t >= 20, info


@pytest.mark.parametrize("algo, kwargs", [(MPCCDCEM, TINY_CDCEM), (MPCCEM, TINY)])
@pytest.mark.parametrize("space", [spaces.Discrete(3), spaces.MultiDiscrete([2, 3])])
def test_discrete_action_space(algo, kwargs, space) -> None:
    with pytest.raises(ValueError, match="Box action space"):
        algo("MlpPolicy", _Env(action_space=space), **kwargs)


def test_unbounded_action_space() -> None:
    with pytest.raises(ValueError, match="bounded"):
        MPCCEM("MlpPolicy", _Env(action_space=spaces.Box(-np.inf, np.inf, (2,), np.float32)), **TINY)


def test_image_observation_space() -> None:
    with pytest.raises(ValueError, match="flat vector observations"):
        MPCCEM("MlpPolicy", _Env(observation_space=spaces.Box(0, 255, (8, 8, 3), np.uint8)), **TINY)


def test_missing_cost_signal_names_wrapper() -> None:
    model = MPCCEM("MlpPolicy", _Env(cost=False), **TINY)
    with pytest.raises(ValueError, match="SafetyGymnasiumAdapter|CostFunctionWrapper"):
        model.learn(10)
    assert model._n_updates == 0


def test_nan_observation() -> None:
    model = MPCCEM("MlpPolicy", _Env(nan_at=3), **TINY)
    with pytest.raises(ValueError, match="Non-finite observation"):
        model.learn(30)
    assert model._n_updates == 0
    with pytest.raises(ValueError, match="Non-finite observation"):
        model.predict(np.full((1, 3), np.nan, dtype=np.float32))


def test_elites_exceed_samples() -> None:
    with pytest.raises(ValueError, match="n_elites"):
        MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", **{**TINY_CDCEM, "n_samples": 10, "n_elites": 20})


@pytest.mark.parametrize("alpha", [-0.1, 1.5])
def test_alpha_outside_unit_interval(alpha: float) -> None:
    with pytest.raises(ValueError, match="alpha"):
        MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", alpha=alpha, **TINY_CDCEM)


def test_tsinf_particles_must_divide() -> None:
    with pytest.raises(ValueError, match="n_particles"):
        MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", **{**TINY_CDCEM, "n_particles": 3})


class _NaNAt(gym.Wrapper):
    """SafeHazardPoint-v0 whose ``at``-th step (counted over episodes, from 1) gives a NaN reward or cost."""

    def __init__(self, at: int, what: str) -> None:
        super().__init__(gym.make("SafeHazardPoint-v0", max_episode_steps=30))
        self.at, self.what, self.t = at, what, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        if self.t == self.at:
            if self.what == "reward":
                reward = float("nan")
            else:
                info = {**info, "cost": float("nan")}
        return obs, reward, terminated, truncated, info


@pytest.mark.parametrize("algo, kwargs", [(MPCCDCEM, TINY_CDCEM), (MPCCEM, TINY)], ids=["mpc_cdcem", "mpc_cem"])
@pytest.mark.parametrize("what, named", [("reward", "reward"), ("cost", "info['cost']")])
def test_non_finite_reward_or_cost_refused_at_its_step(algo, kwargs, what: str, named: str, tmp_path) -> None:
    # Learned reward and cost models (use_env_functions=False): a NaN that got in would reach their weights at
    # the update at step 80; it arrives at step 57, after the first update (step 40).
    model = algo("MlpPolicy", _NaNAt(57, what), seed=0, use_env_functions=False, **kwargs)
    with pytest.raises(ValueError, match=r"num_timesteps=57, env index 0") as error:
        model.learn(120)
    assert named in str(error.value) and "finite" in str(error.value)
    assert model.num_timesteps == 56 and model._n_updates == 1
    assert model.replay_buffer.size() == 56  # the bad step never entered the replay buffer
    for name, param in model.policy.state_dict().items():
        assert th.isfinite(param).all(), name
    stored = model.replay_buffer
    assert np.isfinite(stored.rewards[:56]).all() and np.isfinite(stored.costs[:56]).all()
    model.save(tmp_path / "model.zip")  # the model is still good to save and load
    assert type(model).load(tmp_path / "model.zip").policy.dynamics is not None


class _SixTuple(_Env):
    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, info["cost"], terminated, truncated, {}


def test_safety_gymnasium_six_tuple_names_the_adapter() -> None:
    model = MPCCEM("MlpPolicy", _SixTuple(), **TINY)
    with pytest.raises(ValueError, match="MPCCEM.*SafetyGymnasiumAdapter"):
        model.learn(10)
    assert model.num_timesteps == 0
