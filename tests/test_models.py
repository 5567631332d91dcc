"""Tests of the learned reward / cost models and the choice of planning functions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_cdcem.common.models.cost_reward import CostModel, RewardModel
from sb3_cdcem.common.mpc.env_functions import env_function, resolve_functions
from sb3_cdcem.envs.hazard_point import HazardPointEnv


def _disc_data(n: int, seed: int) -> tuple[th.Tensor, th.Tensor]:
    g = th.Generator().manual_seed(seed)
    x = th.rand(n, 3, generator=g) * 4 - 2 + th.tensor([0.0, 0.0, 10.0])  # third feature offset: needs z-scoring
    costs = (th.linalg.vector_norm(x[:, :2], dim=-1) < 0.6).float()  # ~7 % violations
    return x, costs


def test_cost_model_learns_rare_violations() -> None:
    th.manual_seed(0)
    model = CostModel(3)
    x, costs = _disc_data(4000, 0)
    assert 0.03 < costs.mean() < 0.12
    info = model.fit(x, costs, epochs=30, batch_size=128, optimizer=th.optim.Adam(model.parameters(), lr=1e-3),
                     generator=th.Generator().manual_seed(1))
    assert set(info) == {"cost_model_loss", "cost_model_accuracy", "cost_model_recall"}
    assert info["cost_model_accuracy"] > 0.9 and info["cost_model_recall"] > 0.85
    xt, ct = _disc_data(2000, 5)
    p = model.probability(xt.reshape(4, 500, 3))
    assert p.shape == (4, 500) and ((p > 0) & (p < 1)).all()
    pred = p.reshape(-1) > 0.5
    assert (pred == (ct > 0)).float().mean() > 0.9
    th.testing.assert_close(th.sigmoid(model(xt)), model.probability(xt))
    # Gradients reach the input (used through the rollout).
    xg = xt[:10].clone().requires_grad_(True)
    model.probability(xg).sum().backward()
    assert xg.grad is not None and xg.grad.abs().sum() > 0


def test_class_balancing_raises_recall() -> None:
    x, costs = _disc_data(1500, 2)
    recalls = {}
    for balance in (True, False):
        th.manual_seed(0)
        model = CostModel(3, hidden_sizes=(32,))
        recalls[balance] = model.fit(x, costs, epochs=15, batch_size=128, holdout_ratio=0.0, balance_classes=balance,
                                     optimizer=th.optim.Adam(model.parameters(), lr=3e-3),
                                     generator=th.Generator().manual_seed(0))["cost_model_recall"]
    assert recalls[True] > recalls[False] + 0.1, recalls


def test_reward_model_fits() -> None:
    th.manual_seed(0)
    g = th.Generator().manual_seed(0)
    obs, nxt = th.randn(3000, 2, generator=g), th.randn(3000, 2, generator=g)
    act = th.rand(3000, 1, generator=g) * 2 - 1
    rew = 10.0 * (obs[:, 0] - nxt[:, 0]) + act[:, 0] + 3.0
    model = RewardModel(2, 1)
    opt = th.optim.Adam(model.parameters(), lr=1e-3)
    info = model.fit(obs, act, nxt, rew, epochs=30, batch_size=128, optimizer=opt, generator=g)
    assert set(info) == {"reward_model_loss", "reward_model_val_mse"}
    assert info["reward_model_val_mse"] < 0.02 * rew.var()
    pred = model(obs[:12].reshape(3, 4, 2), act[:12].reshape(3, 4, 1), nxt[:12].reshape(3, 4, 2))
    assert pred.shape == (3, 4)
    th.testing.assert_close(pred.reshape(-1), rew[:12], atol=0.6, rtol=0)


def test_resolve_functions() -> None:
    env = HazardPointEnv()

    def user_reward(o: th.Tensor, a: th.Tensor, n: th.Tensor) -> th.Tensor:
        return n[..., 0]

    fn, cfn = resolve_functions(user_reward, None, env)
    assert fn is user_reward and cfn.__name__ == "torch_cost"
    for wrapped in (env, gym.make("SafeHazardPoint-v0"), DummyVecEnv([HazardPointEnv, HazardPointEnv])):
        fn, cfn = resolve_functions(None, None, wrapped)
        assert fn.__name__ == "torch_reward" and cfn.__name__ == "torch_cost"
        o, n = th.zeros(5, 4), th.zeros(5, 4)
        assert th.equal(cfn(o, th.zeros(5, 2), n), th.ones(5))  # the origin is inside the hazard
        assert env_function(wrapped, "no_such_function") is None
    # The env's functions are ignored on request, and an env without them leaves both to be learned.
    assert resolve_functions(None, None, env, use_env_functions=False) == (None, None)
    assert resolve_functions(None, None, gym.make("Pendulum-v1")) == (None, None)
    assert resolve_functions(None, None, DummyVecEnv([lambda: gym.make("Pendulum-v1")])) == (None, None)
    assert resolve_functions(None, None, None) == (None, None)
    with pytest.raises(ValueError, match="cost_fn must be a callable"):
        resolve_functions(None, 3.0, env)  # type: ignore[arg-type]
    with pytest.warns(UserWarning, match="VecNormalize"):
        env_function(VecNormalize(DummyVecEnv([HazardPointEnv])), "torch_cost")


def test_bad_fit_input() -> None:
    model = CostModel(3)
    opt = th.optim.Adam(model.parameters())
    with pytest.raises(ValueError, match="CostModel.fit"):
        model.fit(np.zeros((10, 2)), np.zeros(10), 1, 4, opt)
    with pytest.raises(ValueError, match="at least 2"):
        model.fit(np.zeros((1, 3)), np.zeros(1), 1, 4, opt)
    with pytest.raises(ValueError, match="batch_size"):
        model.fit(np.zeros((10, 3)), np.zeros(10), 1, 0, opt)
    with pytest.raises(ValueError, match="holdout_ratio"):
        model.fit(np.zeros((10, 3)), np.zeros(10), 1, 4, opt, holdout_ratio=1.0)
    rmodel = RewardModel(2, 1)
    with pytest.raises(ValueError, match="RewardModel.fit"):
        rmodel.fit(np.zeros((10, 2)), np.zeros((10, 2)), np.zeros((10, 2)), np.zeros(10), 1, 4,
                   th.optim.Adam(rmodel.parameters()))
