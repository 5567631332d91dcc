"""Bring your own environment: a cost function on a gymnasium env, or a Safety-Gymnasium-style env.

    python examples/custom_env.py --timesteps 20000

1. ``CostFunctionWrapper``: Pendulum-v1 with cost 1 whenever the angular speed exceeds 4 rad/s.
2. ``SafetyGymnasiumAdapter``: an env whose ``step`` returns ``(obs, reward, cost, terminated, truncated, info)``
   (Safety-Gymnasium's 6-tuple) becomes a gymnasium env with ``info["cost"]``.
Both train PPO-Lagrangian and are evaluated for return and episodic cost.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_cdcem import PPOLagrangian
from sb3_cdcem.common.env_util import make_cost_vec_env
from sb3_cdcem.common.evaluation import evaluate_with_cost
from sb3_cdcem.envs.wrappers import CostFunctionWrapper, SafetyGymnasiumAdapter


def fast_spin_cost(obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray, info: dict[str, Any]) -> float:
    """Pendulum observation is (cos theta, sin theta, theta_dot): cost 1 above 4 rad/s."""
    return float(abs(next_obs[2]) > 4.0)


class LineWorld:
    """A Safety-Gymnasium-style toy: walk right along a line; the zone [0.4, 0.6] costs 1 per step."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        self.x, self.t = -1.0, 0
        return np.array([self.x], np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, float, bool, bool, dict]:
        old = self.x
        self.x = float(np.clip(self.x + 0.1 * float(np.clip(action[0], -1, 1)), -1.0, 1.0))
        self.t += 1
        cost = float(0.4 <= self.x <= 0.6)
        return np.array([self.x], np.float32), self.x - old, cost, False, self.t >= 50, {}


def train_and_evaluate(name: str, make_env: Any, timesteps: int, cost_limit: float) -> None:
    env = make_cost_vec_env(make_env, n_envs=2, seed=0)
    model = PPOLagrangian("MlpPolicy", env, cost_limit=cost_limit, n_steps=max(64, min(1024, timesteps // 2)),
                          batch_size=64, seed=0)
    model.learn(timesteps)
    rewards, costs, _ = evaluate_with_cost(model, make_cost_vec_env(make_env, n_envs=1, seed=1), n_eval_episodes=2)
    print(f"{name}: return {rewards.mean():.2f}, episodic cost {costs.mean():.2f} (limit {cost_limit})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=int(os.environ.get("EXAMPLE_TIMESTEPS", 20_000)))
    args = parser.parse_args()
    train_and_evaluate("Pendulum-v1 + CostFunctionWrapper",
                       lambda: CostFunctionWrapper(gym.make("Pendulum-v1"), fast_spin_cost), args.timesteps, 10.0)
    train_and_evaluate("LineWorld + SafetyGymnasiumAdapter", lambda: SafetyGymnasiumAdapter(LineWorld()),
                       args.timesteps, 2.0)


if __name__ == "__main__":
    main()
