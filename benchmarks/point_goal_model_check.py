"""How well the PETS ensemble predicts Point-Goal's goal coordinates from random data.

Fits a 5-member ensemble on n random agent steps (action repeat 5) of ``SafePointGoal1-v0`` in
coordinates mode and, on 400 held-out steps, prints the relative MSE of the predicted change of the
robot-frame goal vector (1.0 = no better than its mean) and the correlation of the predicted with the
true change of the goal distance (the planner's reward signal).

Run: ``python benchmarks/point_goal_model_check.py``
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch as th

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem.common.dynamics import ProbabilisticEnsemble
from sb3_cdcem.envs.wrappers import ActionRepeat


def collect(env: gym.Env, n: int, seed: int, rng: np.random.Generator) -> list[th.Tensor]:
    """``n`` random transitions as float32 tensors (obs, action, next_obs)."""
    obs_list, act_list, next_list = [], [], []
    obs, _ = env.reset(seed=seed)
    for _ in range(n):
        action = rng.uniform(-1, 1, 2).astype(np.float32)
        nxt, _, terminated, truncated, _ = env.step(action)
        obs_list.append(obs)
        act_list.append(action)
        next_list.append(nxt)
        obs = nxt
        if terminated or truncated:
            obs, _ = env.reset()
    return [th.as_tensor(np.array(x), dtype=th.float32) for x in (obs_list, act_list, next_list)]


def main() -> None:
    env = ActionRepeat(gym.make("SafePointGoal1-v0", obs_mode="coordinates"), 5)
    rng = np.random.default_rng(0)
    goal = env.unwrapped.obs_slices["goal"]
    test_obs, test_act, test_next = collect(env, 400, 99, rng)
    print("| random agent steps | val MSE (z-scored) | goal-vector change rel. MSE "
          "| corr(predicted, true distance change) |")
    print("|---:|---:|---:|---:|")
    for n in (200, 1000, 3000):
        obs, act, nxt = collect(env, n, 1, rng)
        model = ProbabilisticEnsemble(obs.shape[1], 2, ensemble_size=5, n_elites=5)
        info = model.fit(obs, act, nxt, epochs=50, batch_size=256, optimizer=th.optim.Adam(model.parameters(), lr=1e-3),
                         generator=th.Generator().manual_seed(0))
        with th.no_grad():
            mean, _ = model(test_obs, test_act)
        pred = test_obs + mean.mean(0)
        true_delta, pred_delta = (test_next - test_obs)[:, goal], (pred - test_obs)[:, goal]
        rel = float((pred_delta - true_delta).pow(2).mean() / true_delta.var(0).mean())
        d0, d_true, d_pred = (x[:, goal].norm(dim=-1) for x in (test_obs, test_next, pred))
        corr = np.corrcoef((d_pred - d0).numpy(), (d_true - d0).numpy())[0, 1]
        print(f"| {n} | {info['val_mse']:.3f} | {rel:.3f} | {corr:.3f} |")


if __name__ == "__main__":
    main()
