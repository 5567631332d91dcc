"""A short MPC-CDCEM training on the small task, with TensorBoard logs.

Run: ``python -m sb3_cdcem.demo [--timesteps 1500] [--logdir runs/demo]``, then
``tensorboard --logdir runs/demo``.
"""

from __future__ import annotations

import argparse
import os

import gymnasium as gym
import numpy as np

from sb3_cdcem import MPCCDCEM


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=1500)
    parser.add_argument("--logdir", default=os.path.join("runs", "demo"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    model = MPCCDCEM(
        "MlpPolicy", "SafeHazardPoint-v0", n_samples=200, n_elites=20, n_iterations=4, horizon=15, latent_horizon=5,
        ensemble_size=5, n_model_elites=5, n_particles=5, learning_starts=100, update_interval=200,
        dynamics_epochs=20, tensorboard_log=args.logdir, seed=args.seed, verbose=1,
    )
    model.learn(args.timesteps, log_interval=1, progress_bar=False)
    env = gym.make("SafeHazardPoint-v0")
    obs, _ = env.reset(seed=args.seed)
    state, start, ret, cost, reached = None, True, 0.0, 0.0, False
    for _ in range(100):
        action, state = model.predict(obs[None], state=state, episode_start=np.array([start]), deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action[0])
        ret, cost, start, reached = ret + float(reward), cost + info["cost"], False, reached or info["goal_reached"]
        if terminated or truncated:
            break
    print(f"\nViolations during training: {model.total_violations}")
    print(f"Evaluation episode: return {ret:.2f}, cost {cost:.0f}, goal reached: {reached}")
    print(f"TensorBoard logs: {os.path.abspath(model.logger.dir or args.logdir)}")
    print(f"Watch them with: tensorboard --logdir {args.logdir}")


if __name__ == "__main__":
    main()
