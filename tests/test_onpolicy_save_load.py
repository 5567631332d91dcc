"""Save/load round trips of PPO-Lagrangian and CPO, and their errors on bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from constrained_toy import ToyConstrainedEnv
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from sb3_cdcem.cpo import CPO
from sb3_cdcem.ppo_lagrangian import PPOLagrangian

ALGOS = [
    (PPOLagrangian, {"n_steps": 40, "batch_size": 20, "n_epochs": 2, "lagrange_method": "gradient"}),
    (PPOLagrangian, {"n_steps": 40, "batch_size": 20, "n_epochs": 2, "lagrange_method": "pid"}),
    (CPO, {"n_steps": 40, "batch_size": 20, "n_critic_epochs": 2}),
]


def _opt_state_equal(a: dict, b: dict) -> bool:
    if a["param_groups"] != b["param_groups"] or a["state"].keys() != b["state"].keys():
        return False
    return all(
        th.equal(th.as_tensor(a["state"][k][n]), th.as_tensor(b["state"][k][n]))
        for k in a["state"] for n in a["state"][k]
    )


@pytest.mark.parametrize("cls, kwargs", ALGOS)
def test_save_load_round_trip(cls: type, kwargs: dict, tmp_path) -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=2, env_kwargs={"horizon": 10})
    model = cls("MlpPolicy", env, cost_limit=0.5, seed=0, policy_kwargs={"cost_net_arch": [16]}, **kwargs)
    model.learn(240)
    path = tmp_path / "model.zip"
    model.save(path)
    loaded = cls.load(path, env=env)

    obs = np.random.default_rng(0).uniform(-1, 1, size=(32, 2)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    obs_t = th.as_tensor(obs)
    with th.no_grad():
        np.testing.assert_array_equal(model.policy.predict_cost_values(obs_t).numpy(),
                                      loaded.policy.predict_cost_values(obs_t).numpy())
    assert loaded.policy.cost_net_arch == [16]
    assert _opt_state_equal(model.policy.optimizer.state_dict(), loaded.policy.optimizer.state_dict())
    assert loaded.cost_limit == 0.5
    assert list(loaded.ep_cost_buffer) == list(model.ep_cost_buffer)
    if cls is PPOLagrangian:
        assert model.lagrange.value > 0.001
        assert loaded.lagrange.value == model.lagrange.value
        assert loaded.lagrange.method == kwargs["lagrange_method"]
        assert _opt_state_equal(model.lagrange.optimizer.state_dict(), loaded.lagrange.optimizer.state_dict())
        assert loaded.lagrange.state_dict()["pid_integral"] == model.lagrange.state_dict()["pid_integral"]
        # the next multiplier update is the same
        assert loaded.lagrange.update(3.0) == pytest.approx(model.lagrange.update(3.0))
    else:
        assert loaded.last_nu == model.last_nu
        critic_ids = {id(p) for p in loaded.policy.critic_parameters()}
        assert all(id(p) in critic_ids for group in loaded.policy.optimizer.param_groups for p in group["params"])
    loaded.learn(80)  # it keeps training


@pytest.mark.parametrize("cls", [PPOLagrangian, CPO])
def test_missing_cost_names_the_wrapper(cls: type) -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=1, env_kwargs={"with_cost": False})
    model = cls("MlpPolicy", env, n_steps=16, batch_size=16)
    with pytest.raises(ValueError, match="CostFunctionWrapper"):
        model.learn(16)


@pytest.mark.parametrize("cls", [PPOLagrangian, CPO])
def test_negative_cost_limit(cls: type) -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=1)
    with pytest.raises(ValueError, match="cost_limit"):
        cls("MlpPolicy", env, n_steps=16, batch_size=16, cost_limit=-1.0)


@pytest.mark.parametrize("space", [spaces.MultiBinary(2), spaces.MultiDiscrete([2, 3])])
def test_cpo_rejects_unsupported_action_spaces(space: spaces.Space) -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=1, env_kwargs={"action_space": space})
    with pytest.raises(ValueError, match="CPO supports the action spaces Box, Discrete"):
        CPO("MlpPolicy", env)


def test_bad_policy_and_buffer() -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=1)
    from stable_baselines3.common.buffers import RolloutBuffer
    from stable_baselines3.common.policies import ActorCriticPolicy

    with pytest.raises(ValueError, match="CostActorCriticPolicy"):
        PPOLagrangian(ActorCriticPolicy, env, n_steps=16, batch_size=16)
    with pytest.raises(ValueError, match="CostRolloutBuffer"):
        CPO("MlpPolicy", env, rollout_buffer_class=RolloutBuffer)
    with pytest.raises(ValueError, match="target_kl"):
        CPO("MlpPolicy", env, target_kl=0.0)


def test_rl_zoo_keywords() -> None:
    env = make_vec_env(ToyConstrainedEnv, n_envs=1)
    for cls in (PPOLagrangian, CPO):
        model = cls("MlpPolicy", env=env, tensorboard_log=None, seed=3, verbose=0, device="cpu",
                    policy_kwargs={"net_arch": {"pi": [8], "vf": [8]}}, n_steps=16, batch_size=16)
        assert model.seed == 3 and model.device == th.device("cpu")
        assert model.policy.cost_net_arch == [8]
