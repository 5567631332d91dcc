"""The quickstart: MPC-CEM and MPC-CDCEM learn the small task; MPC-CEM drives through the hazard, MPC-CDCEM goes round.

Run: ``python -m sb3_cdcem.demo [--timesteps 1200] [--logdir runs/demo] [--seed 0]``, then
``tensorboard --logdir runs/demo``.

Both agents learn ``SafeHazardPoint-v0`` (a point that must reach a goal behind a hazard disc) for the same budget
with the same small planner and models (100 samples, horizon 12, 3 ensemble members), each with a progress bar.
The demo then prints, for both, the steps spent inside the hazard during training and one deterministic
evaluation episode's return and cost. With the default budget (about a minute on a 2-core laptop CPU) MPC-CEM has
learned to take the straight line through the hazard (cost 8-9 per episode) and MPC-CDCEM the way round it
(cost 0, a slightly lower return).
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_cdcem import MPCCDCEM, MPCCEM
from sb3_cdcem.common.mpc.base import BaseMPC

#: The small planner and models both agents share (chosen so that the demo runs in about a minute).
SETTINGS: dict[str, Any] = dict(
    n_samples=100, n_elites=10, n_iterations=3, horizon=12, learning_starts=100, update_interval=150,
    dynamics_epochs=15, ensemble_size=3, n_model_elites=3, n_particles=3,
)


def evaluate_episode(model: BaseMPC, seed: int, max_steps: int = 200) -> tuple[float, float, bool]:
    """One deterministic episode of the planner.

    :param model: the trained agent
    :param seed: seed of the episode
    :param max_steps: step limit
    :return: return, cost and whether the goal was reached
    """
    env = gym.make("SafeHazardPoint-v0")
    obs, _ = env.reset(seed=seed)
    state, start, ret, cost, reached = None, True, 0.0, 0.0, False
    for _ in range(max_steps):
        action, state = model.predict(obs[None], state=state, episode_start=np.array([start]), deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action[0])
        ret, cost, start = ret + float(reward), cost + float(info["cost"]), False
        reached = reached or bool(info.get("goal_reached", False))
        if terminated or truncated:
            break
    env.close()
    return ret, cost, reached


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    """Entry point of ``python -m sb3_cdcem.demo``.

    :param argv: command-line arguments (default: ``sys.argv[1:]``)
    :return: per agent: ``violations``, ``return``, ``cost``, ``seconds``
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=1200, help="training steps of each agent")
    parser.add_argument("--logdir", default=os.path.join("runs", "demo"), help="TensorBoard folder")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    agents: dict[str, tuple[type[BaseMPC], dict[str, Any]]] = {
        "MPC-CEM": (MPCCEM, {}),
        "MPC-CDCEM": (MPCCDCEM, dict(latent_horizon=4, decoder_gradient_steps=5)),
    }
    results: dict[str, dict[str, float]] = {}
    for name, (cls, extra) in agents.items():
        print(f"Training {name} for {args.timesteps} steps on SafeHazardPoint-v0 ...", flush=True)
        start = time.perf_counter()
        model = cls("MlpPolicy", "SafeHazardPoint-v0", tensorboard_log=args.logdir, seed=args.seed,
                    **SETTINGS, **extra)
        model.learn(args.timesteps, progress_bar=not args.no_progress)
        ret, cost, reached = evaluate_episode(model, args.seed)
        results[name] = {"violations": float(model.total_violations), "return": ret, "cost": cost,
                         "goal_reached": float(reached), "seconds": time.perf_counter() - start}
    print("\n| agent | steps in the hazard during training | evaluation episode: return | cost | goal reached |")
    print("|---|---:|---:|---:|:---:|")
    for name, r in results.items():
        print(f"| {name} | {r['violations']:.0f} | {r['return']:.2f} | {r['cost']:.0f} | "
              f"{'yes' if r['goal_reached'] else 'no'} |")
    cem, cdcem = results["MPC-CEM"], results["MPC-CDCEM"]
    if args.timesteps < 1000:
        print(f"\n{args.timesteps} steps are too few for the agents to learn the task: the comparison above shows "
              "nothing yet (use the default --timesteps 1200).")
    elif cdcem["cost"] < cem["cost"]:
        print(f"\nMPC-CEM drives through the hazard (cost {cem['cost']:.0f}); MPC-CDCEM goes round it "
              f"(cost {cdcem['cost']:.0f}) at {cdcem['return'] / max(cem['return'], 1e-9):.0%} of the return.")
    print(f"TensorBoard logs: {os.path.abspath(args.logdir)}")
    print(f"Watch them with: tensorboard --logdir {args.logdir}")
    return results


if __name__ == "__main__":
    main()
