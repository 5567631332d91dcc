"""Tests of the cost-signal contract adapters."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_cdcem.common.cost_signal import costs_from_infos
from sb3_cdcem.envs.point_goal import PointGoalEnv
from sb3_cdcem.envs.wrappers import CostFunctionWrapper, SafetyGymnasiumAdapter, ToSafetyGymnasium


class SixTupleEnv(gymnasium.Env):
    """1-D point with Safety-Gymnasium's step API: cost 1 while x > 0.5."""

    metadata = {"render_modes": []}

    def __init__(self) -> None:
        self.observation_space = spaces.Box(-2.0, 2.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.x = 0.0
        self.t = 0
        self.marker = "inner"

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-0.5, 0.5))
        self.t = 0
        return np.array([self.x], np.float32), {}

    def step(self, action: np.ndarray):
        self.x = float(np.clip(self.x + 0.3 * float(np.asarray(action).reshape(-1)[0]), -2.0, 2.0))
        self.t += 1
        cost = np.float32(self.x > 0.5)  # a numpy scalar, as Safety-Gymnasium may give
        return np.array([self.x], np.float32), -abs(self.x), cost, False, self.t >= 50, {"cost_zone": float(cost)}


class DuckSixTupleEnv:
    """The same task without subclassing gymnasium.Env."""

    def __init__(self) -> None:
        self._inner = SixTupleEnv()
        self.observation_space = self._inner.observation_space
        self.action_space = self._inner.action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        return self._inner.reset(seed=seed, options=options)

    def step(self, action: np.ndarray):
        return self._inner.step(action)


def rollout(env: Any, actions: np.ndarray, seed: int) -> list[tuple]:
    out = [env.reset(seed=seed)[0].tolist()]
    for a in actions:
        step = env.step(a)
        out.append(tuple(x.tolist() if isinstance(x, np.ndarray) else x for x in step))
    return out


ACTIONS = np.random.default_rng(0).uniform(-1, 1, (40, 1)).astype(np.float32)


@pytest.mark.parametrize("make", [SixTupleEnv, DuckSixTupleEnv])
def test_adapter_gives_contract_and_passes_check_envs(make):
    env = SafetyGymnasiumAdapter(make())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(SafetyGymnasiumAdapter(make()), warn=True)
    env.reset(seed=0)
    costs = []
    for _ in range(10):
        _, reward, terminated, truncated, info = env.step(np.array([1.0], np.float32))
        assert type(info["cost"]) is float and isinstance(reward, float)
        costs.append(info["cost"])
        assert info["cost"] == info["cost_zone"]
    assert costs[0] == 0.0 and costs[-1] == 1.0  # the point walks into the cost zone
    assert costs_from_infos([info]).tolist() == [1.0]


def test_adapter_rejects_wrong_tuples_and_costs():
    class FiveTuple(SixTupleEnv):
        def step(self, action):
            obs, r, c, te, tr, info = super().step(action)
            return obs, r, te, tr, info

    class VectorCost(SixTupleEnv):
        def step(self, action):
            obs, r, c, te, tr, info = super().step(action)
            return obs, r, np.array([c, c]), te, tr, info

    for cls, match in ((FiveTuple, "expected 6"), (VectorCost, "scalar")):
        env = SafetyGymnasiumAdapter(cls())
        env.reset(seed=0)
        with pytest.raises(ValueError, match=match):
            env.step(np.zeros(1, np.float32))
    with pytest.raises(ValueError, match="step"):
        SafetyGymnasiumAdapter(object())


def test_adapter_forwards_attributes():
    env = SafetyGymnasiumAdapter(SixTupleEnv())
    assert env.get_wrapper_attr("marker") == "inner"
    assert env.env.marker == "inner"


def test_round_trip_six_tuple_env():
    base = rollout(SixTupleEnv(), ACTIONS, seed=3)
    back = rollout(ToSafetyGymnasium(SafetyGymnasiumAdapter(SixTupleEnv())), ACTIONS, seed=3)
    assert len(base) == len(back)
    for b, r in zip(base[1:], back[1:]):
        assert b[0] == r[0] and b[1] == r[1] and float(b[2]) == r[2] and b[3:5] == r[3:5]
        assert r[5]["cost"] == r[2]  # the 6-tuple view keeps info["cost"]
    assert base[0] == back[0]


def test_round_trip_contract_env():
    actions = np.random.default_rng(1).uniform(-1, 1, (60, 2))
    base = rollout(PointGoalEnv(level=1), actions, seed=5)
    back = rollout(SafetyGymnasiumAdapter(ToSafetyGymnasium(PointGoalEnv(level=1))), actions, seed=5)
    assert base == back
    six = ToSafetyGymnasium(PointGoalEnv(level=1))
    six.reset(seed=5)
    assert len(six.step(actions[0])) == 6
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(SafetyGymnasiumAdapter(ToSafetyGymnasium(PointGoalEnv(level=1))), skip_render_check=True)


def test_to_safety_gymnasium_needs_cost():
    env = ToSafetyGymnasium(gymnasium.make("Pendulum-v1"))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="CostFunctionWrapper"):
        env.step(np.zeros(1, np.float32))


def test_cost_function_wrapper_sees_obs_action_next_obs():
    seen: list[tuple] = []

    def cost_fn(obs, action, next_obs, info):
        seen.append((obs.copy(), np.array(action), next_obs.copy()))
        return np.float64(next_obs[0] < 0.0)  # cos(theta) < 0: pendulum below the horizontal

    env = CostFunctionWrapper(gymnasium.make("Pendulum-v1"), cost_fn)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1, np.float32))
    obs, _ = env.reset(seed=0)
    prev = obs
    for _ in range(20):
        a = env.action_space.sample()
        nxt, _, _, _, info = env.step(a)
        assert type(info["cost"]) is float and info["cost"] == float(nxt[0] < 0.0)
        np.testing.assert_array_equal(seen[-1][0], prev)
        np.testing.assert_array_equal(seen[-1][2], nxt)
        prev = nxt
    with pytest.raises(ValueError, match="callable"):
        CostFunctionWrapper(gymnasium.make("Pendulum-v1"), 3.0)


def test_cost_function_wrapper_in_vec_env_and_bad_cost():
    venv = DummyVecEnv([lambda: CostFunctionWrapper(gymnasium.make("Pendulum-v1"), lambda o, a, n, i: 0.5)] * 2)
    venv.reset()
    _, _, _, infos = venv.step(np.zeros((2, 1), np.float32))
    np.testing.assert_array_equal(costs_from_infos(infos), [0.5, 0.5])
    bad = CostFunctionWrapper(gymnasium.make("Pendulum-v1"), lambda o, a, n, i: float("nan"))
    bad.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        bad.step(np.zeros(1, np.float32))


def test_action_repeat_sums_rewards_and_costs_and_stops_at_truncation() -> None:
    import gymnasium as gym

    import sb3_cdcem.envs  # noqa: F401
    from sb3_cdcem.envs.wrappers import ActionRepeat

    base = gym.make("SafeHazardPoint-v0", max_episode_steps=7)
    env = ActionRepeat(gym.make("SafeHazardPoint-v0", max_episode_steps=7), repeat=3)
    base.reset(seed=0)
    env.reset(seed=0)
    action = np.array([1.0, 0.0], dtype=np.float32)
    rewards, costs = [], []
    for _ in range(7):
        _, r, _, _, info = base.step(action)
        rewards.append(r)
        costs.append(info["cost"])
    obs, r, terminated, truncated, info = env.step(action)
    assert info["repeated_steps"] == 3 and np.isclose(r, sum(rewards[:3])) and info["cost"] == sum(costs[:3])
    env.step(action)
    obs, r, terminated, truncated, info = env.step(action)  # steps 7 (truncation) stops the repetition
    assert truncated and info["repeated_steps"] == 1 and np.isclose(r, rewards[6])
    assert hasattr(env.unwrapped, "torch_reward")
    with pytest.raises(ValueError, match="repeat"):
        ActionRepeat(base, repeat=0)


class CostlessEnv(gymnasium.Env):
    """A 1-D env whose info has no cost (``cost_every`` > 0: a cost only every ``cost_every``-th step)."""

    def __init__(self, cost_every: int = 0) -> None:
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.cost_every = cost_every
        self.t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action: np.ndarray):
        self.t += 1
        info: dict[str, Any] = {"t": self.t}
        if self.cost_every and self.t % self.cost_every == 0:
            info["cost"] = 1.0
        return np.zeros(1, np.float32), 1.0, False, False, info


def test_action_repeat_leaves_a_missing_cost_missing() -> None:
    from sb3_cdcem.envs.wrappers import ActionRepeat

    env = ActionRepeat(CostlessEnv(), repeat=3)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(1, np.float32))
    assert reward == 3.0 and info["repeated_steps"] == 3
    assert "cost" not in info  # not a made-up 0.0
    with pytest.raises(ValueError, match=r"no info\['cost'\]"):  # so the algorithms' missing-cost error fires
        costs_from_infos([info])
    partial = ActionRepeat(CostlessEnv(cost_every=2), repeat=3)
    partial.reset(seed=0)
    with pytest.raises(ValueError, match="1 of the 3 repeated steps"):
        partial.step(np.zeros(1, np.float32))
    every = ActionRepeat(CostlessEnv(cost_every=1), repeat=3)
    every.reset(seed=0)
    assert every.step(np.zeros(1, np.float32))[4]["cost"] == 3.0
