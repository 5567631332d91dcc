"""The MPC policy's planning paths."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_cdcem.common.mpc.policies import MPCPolicy
from sb3_cdcem.common.planning.cem import CEMConfig


def _policy(propagation: str) -> MPCPolicy:
    th.manual_seed(0)
    policy = MPCPolicy(
        spaces.Box(-np.inf, np.inf, (3,), np.float32), spaces.Box(-1, 1, (2,), np.float32), lambda _: 1e-3,
        planner=CEMConfig(n_samples=12, n_elites=3, n_iterations=3, kappa=1.0, alpha=0.5), horizon=5,
        latent_horizon=2, ensemble_size=3, n_model_elites=2, n_particles=2, propagation=propagation,
        dynamics_hidden=(16,), decoder_hidden=(16,), learn_cost=False, learn_reward=False,
    )
    policy.set_functions(lambda o, a, o2: -o2.pow(2).sum(-1), lambda o, a, o2: (o2[..., 0] > 0.5).float())
    return policy


@pytest.mark.parametrize("propagation", ["tsinf", "ts1"])
def test_checkpointed_plan_gives_the_same_gradients(propagation: str) -> None:
    policy = _policy(propagation)
    obs = th.randn(4, 3)
    grads = []
    for checkpoint in (False, True):
        policy.zero_grad()
        gen = th.Generator().manual_seed(5)
        plan, _ = policy.plan(obs, generator=gen, checkpoint=checkpoint)
        ret, cost = policy.evaluate(obs, plan.unsqueeze(1), th.Generator().manual_seed(6))
        (ret - cost).sum().backward()
        grads.append(th.cat([p.grad.flatten() for p in policy.decoder.parameters()]))
    assert grads[0].abs().sum() > 0
    assert th.allclose(grads[0], grads[1], atol=1e-5, rtol=1e-4)


def test_warm_start_shift_moves_plans_by_one_step() -> None:
    policy = MPCPolicy(spaces.Box(-np.inf, np.inf, (3,), np.float32), spaces.Box(-1, 1, (2,), np.float32),
                       lambda _: 1e-3, horizon=4, latent_horizon=None, learn_cost=False, learn_reward=False)
    plan = th.arange(8.0).reshape(1, 8)
    shifted = policy.shift(plan)
    assert shifted.tolist() == [[2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 0.0, 0.0]]
