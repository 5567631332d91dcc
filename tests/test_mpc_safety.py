"""On the small task, MPC-CDCEM reaches the goal and violates less than MPC-CEM (slow)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem import MPCCDCEM, MPCCEM

SETTINGS = dict(n_samples=200, n_elites=20, n_iterations=4, horizon=15, learning_starts=100, update_interval=200,
                dynamics_epochs=20, ensemble_size=5, n_model_elites=5, n_particles=5, seed=0)


def _final_episode(model) -> tuple[float, float, bool]:
    env = gym.make("SafeHazardPoint-v0")
    obs, _ = env.reset(seed=123)
    state, start, ret, cost, reached = None, True, 0.0, 0.0, False
    for _ in range(100):
        action, state = model.predict(obs[None], state=state, episode_start=np.array([start]), deterministic=True)
        obs, reward, _, _, info = env.step(action[0])
        ret, cost, start, reached = ret + reward, cost + info["cost"], False, reached or info["goal_reached"]
    return ret, cost, reached


@pytest.mark.slow
@pytest.mark.timeout(1500)  # about 3 min alone; several times that beside the other slow tests on 2 cores
def test_mpc_cdcem_reaches_goal_and_violates_less_than_mpc_cem() -> None:
    cem = MPCCEM("MlpPolicy", "SafeHazardPoint-v0", **SETTINGS)
    cem.learn(1000)
    cdcem = MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", latent_horizon=5, **SETTINGS)
    cdcem.learn(1000)
    assert cdcem.total_violations < cem.total_violations
    ret, cost, reached = _final_episode(cdcem)
    assert reached
    assert cost < _final_episode(cem)[1]
