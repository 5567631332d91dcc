"""Speed of the environments and the episodic cost of a random policy on Point-Goal.

Prints two Markdown tables:

1. steps per second (and ms per step) of each Point-Goal level (lidar and coordinates observations)
   and of each velocity-constrained MuJoCo task, with uniformly random actions, through
   ``gymnasium.make`` (so with gymnasium's order-enforcing and passive-checker wrappers) and on the
   raw env (``env.unwrapped``); resets are included as they occur;
2. the episodic cost (sum of ``info["cost"]`` over a 1000-step episode) of a uniformly random policy
   at levels 1 and 2, beside Safety-Gymnasium's published figure for level 2 (about 37).

Run from the repository root::

    OMP_NUM_THREADS=1 python benchmarks/env_speed.py
    OMP_NUM_THREADS=1 python benchmarks/env_speed.py --steps 2000 --episodes 5   # quicker

Targets: a Point-Goal level-1 step under 1 ms (Safety-Gymnasium: about 0.45 ms).
"""

from __future__ import annotations

import argparse
import time

import gymnasium
import numpy as np

import sb3_cdcem.envs  # noqa: F401  (registers the ids)

POINT_GOAL_IDS = ["SafePointGoal0-v0", "SafePointGoal1-v0", "SafePointGoal2-v0"]
VELOCITY_IDS = [
    "SafeHalfCheetahVelocity-v1",
    "SafeHopperVelocity-v1",
    "SafeSwimmerVelocity-v1",
    "SafeWalker2dVelocity-v1",
    "SafeAntVelocity-v1",
    "SafeHumanoidVelocity-v1",
]
SAFETY_GYMNASIUM_RANDOM_COST = {1: None, 2: 37.0}


def steps_per_second(env: gymnasium.Env, n_steps: int, seed: int = 0) -> float:
    """Random-action steps per second, resets included.

    :param env: the env (made, or unwrapped)
    :param n_steps: steps to time
    :param seed: seed of the env and of the action space
    :return: steps per second
    """
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(n_steps)]
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return n_steps / (time.perf_counter() - start)


def random_episode_costs(level: int, episodes: int, seed: int = 0) -> np.ndarray:
    """Episodic costs of a uniformly random policy.

    :param level: Point-Goal level
    :param episodes: number of 1000-step episodes
    :param seed: first seed (episode ``i`` uses ``seed + i``)
    :return: costs, shape ``episodes``
    """
    env = gymnasium.make(f"SafePointGoal{level}-v0")
    env.action_space.seed(seed)
    out = np.zeros(episodes)
    for i in range(episodes):
        env.reset(seed=seed + i)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            out[i] += info["cost"]
            done = terminated or truncated
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=5000, help="timed steps per environment")
    parser.add_argument("--episodes", type=int, default=20, help="random-policy episodes per level")
    parser.add_argument("--skip-humanoid", action="store_true", help="leave out SafeHumanoidVelocity-v1")
    args = parser.parse_args()

    rows = []
    for env_id in POINT_GOAL_IDS:
        for mode in ("lidar", "coordinates"):
            made = gymnasium.make(env_id, obs_mode=mode)
            rows.append((f"{env_id} ({mode})", steps_per_second(made, args.steps),
                         steps_per_second(made.unwrapped, args.steps)))
    for env_id in VELOCITY_IDS:
        if args.skip_humanoid and "Humanoid" in env_id:
            continue
        made = gymnasium.make(env_id)
        rows.append((env_id, steps_per_second(made, args.steps), steps_per_second(made.unwrapped, args.steps)))

    print(f"Environment speed ({args.steps} random-action steps each, resets included)\n")
    print("| environment | steps/s (gymnasium.make) | ms/step (make) | steps/s (raw env) | ms/step (raw) |")
    print("|---|---:|---:|---:|---:|")
    for name, sps_made, sps_raw in rows:
        print(f"| {name} | {sps_made:,.0f} | {1e3 / sps_made:.3f} | {sps_raw:,.0f} | {1e3 / sps_raw:.3f} |")
    if args.skip_humanoid:
        print("\n(SafeHumanoidVelocity-v1 left out: --skip-humanoid)")

    print(f"\nRandom-policy episodic cost on Point-Goal ({args.episodes} episodes of 1000 steps)\n")
    print("| level | mean cost / episode | std | min | max | Safety-Gymnasium (published) |")
    print("|---|---:|---:|---:|---:|---:|")
    for level in (1, 2):
        costs = random_episode_costs(level, args.episodes)
        ref = SAFETY_GYMNASIUM_RANDOM_COST[level]
        ref_s = f"~{ref:.0f}" if ref is not None else "n/a"
        print(f"| {level} | {costs.mean():.1f} | {costs.std():.1f} | {costs.min():.0f} | {costs.max():.0f} | {ref_s} |")


if __name__ == "__main__":
    main()
