"""MPC-CDCEM on the building task against the default set-point schedule (NSU).

    python examples/building_vs_nsu.py --timesteps 20160

Trains on Chicago summer weeks (``SafeBuildingComfort-v0``), then runs both controllers on the test week
(Washington Dulles weather from 1 June, like the paper) and prints HVAC energy, reward and comfort violations.
"""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_cdcem import MPCCDCEM
from sb3_cdcem.common.env_util import make_cost_vec_env
from sb3_cdcem.envs.building import NSUController


def run_week(controller: Any, env: gym.Env) -> dict[str, float]:
    """One test episode: total HVAC energy [kWh], reward and violations."""
    obs, _ = env.reset(seed=0)
    totals = {"energy_kwh": 0.0, "reward": 0.0, "violations": 0.0}
    done, start = False, True
    while not done:
        action, _ = controller.predict(obs[None], episode_start=np.array([start]), deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action[0])
        totals["energy_kwh"] += info["energy_kwh"]
        totals["reward"] += float(reward)
        totals["violations"] += info["cost"]
        done, start = terminated or truncated, False
    return totals


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=None,
                        help="training steps (default: 20,160, two weeks; 288 with --quick)")
    parser.add_argument("--episode-days", type=int, default=7)
    parser.add_argument("--quick", action="store_true",
                        help="smoke test: a tiny planner and 288 steps (too short to show the method)")
    args = parser.parse_args()
    if args.timesteps is None:
        args.timesteps = 288 if args.quick else 20_160
    days = {"episode_days": args.episode_days, "warmup_days": min(2, args.episode_days)}
    steps_per_episode = 144 * args.episode_days
    # The paper's building settings: H = 24 (4 h of 10-minute steps), H_l = 4, 20 epochs, batch 256.
    kwargs = dict(horizon=24, latent_horizon=4, dynamics_epochs=20, dynamics_batch_size=256,
                  learning_starts=min(steps_per_episode, max(50, args.timesteps // 4)), update_interval=144)
    if args.quick:
        kwargs.update(n_samples=32, n_elites=4, n_iterations=2, horizon=6, ensemble_size=2, n_model_elites=1,
                      dynamics_epochs=2, cost_epochs=2, reward_epochs=2, decoder_gradient_steps=1,
                      decoder_n_samples=16, decoder_n_elites=4, update_interval=50)
    env = make_cost_vec_env("SafeBuildingComfort-v0", n_envs=1, seed=0, env_kwargs=days)
    model = MPCCDCEM("MlpPolicy", env, seed=0, **kwargs)
    model.learn(args.timesteps)
    test_env = gym.make("SafeBuildingComfort-v0", weather="dulles", start=(6, 1), **days)
    for name, controller in (("NSU", NSUController()), ("MPC-CDCEM", model)):
        r = run_week(controller, test_env)
        print(f"{name:10s} energy {r['energy_kwh']:10.0f} kWh   reward {r['reward']:9.1f}   "
              f"comfort violations {r['violations']:.0f}")
    if args.quick:
        print(f"Quick mode: a smoke test ({args.timesteps} steps, a tiny planner and models). That is far too short "
              "for MPC-CDCEM to learn the building, so it violates comfort where NSU does not: the numbers above say "
              "nothing about the method. The paper's comparison trains on months of data: see "
              "benchmarks/reproduce_building.py and docs/results_building.md.")


if __name__ == "__main__":
    main()
