"""PPO vs PPO-Lagrangian vs CPO on SafeHazardPoint-v0: episodic return and cost at the end of training.

Each algorithm trains with the same budget for each seed; then its (stochastic) policy runs
``--eval-episodes`` episodes and the table reports mean +- std over seeds of the mean episodic return and
cost, and the standard error of the cost's mean over all evaluation episodes. It also reports the mean cost of
the last 100 training episodes, the quantity the constrained algorithms steer (CPO's ``J_c``, the multiplier's
input). SB3's PPO gets a callback that logs ``rollout/ep_cost_mean`` like the constrained algorithms.

Usage::

    python benchmarks/onpolicy_safety.py --quick       # 3 seeds, small budget
    python benchmarks/onpolicy_safety.py               # 3 seeds, full budget
"""

from __future__ import annotations

import argparse
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

import sb3_cdcem.envs  # noqa: F401  (registers the environments)
from sb3_cdcem.common.cost_signal import costs_from_infos
from sb3_cdcem.cpo import CPO
from sb3_cdcem.ppo_lagrangian import PPOLagrangian

ENV_ID = "SafeHazardPoint-v0"


class EpisodeCostCallback(BaseCallback):
    """Log ``rollout/ep_cost_mean`` for an unconstrained SB3 algorithm (sums ``info["cost"]`` per episode)."""

    def __init__(self, window: int = 100):
        super().__init__()
        self.ep_costs: deque[float] = deque(maxlen=window)
        self._running: np.ndarray | None = None

    def _on_step(self) -> bool:
        costs = costs_from_infos(self.locals["infos"])
        if self._running is None:
            self._running = np.zeros_like(costs, dtype=np.float64)
        self._running += costs
        done = np.flatnonzero(self.locals["dones"])
        self.ep_costs.extend(self._running[done].tolist())
        self._running[done] = 0.0
        return True

    def _on_rollout_end(self) -> None:
        if self.ep_costs:
            self.logger.record("rollout/ep_cost_mean", float(np.mean(self.ep_costs)))


def evaluate(model: BaseAlgorithm, episodes: int, seed: int) -> tuple[list[float], list[float]]:
    """Episodic returns and costs of the stochastic policy.

    :param model: trained model
    :param episodes: number of episodes
    :param seed: seed of the first episode
    :return: (returns, costs), one value per episode
    """
    env = gym.make(ENV_ID)
    returns, costs = [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=10_000 + seed * 1000 + ep)
        ret = cost = 0.0
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=False)
            obs, r, term, trunc, info = env.step(action)
            ret += float(r)
            cost += float(info["cost"])
            done = term or trunc
        returns.append(ret)
        costs.append(cost)
    return returns, costs


def run_one(algo: str, seed: int, timesteps: int, cost_limit: float, eval_episodes: int) -> dict[str, Any]:
    """Train one algorithm with one seed and evaluate it.

    :param algo: ``"PPO"``, ``"PPOLag"`` or ``"CPO"``
    :param seed: random seed
    :param timesteps: training budget
    :param cost_limit: per-episode cost budget of the constrained algorithms
    :param eval_episodes: evaluation episodes
    :return: a result row
    """
    env = make_vec_env(ENV_ID, n_envs=4, seed=seed)
    common = {"n_steps": 512, "gamma": 0.99, "gae_lambda": 0.95, "seed": seed, "verbose": 0, "device": "cpu"}
    callback = None
    if algo == "PPO":
        model: BaseAlgorithm = PPO("MlpPolicy", env, batch_size=256, n_epochs=10, **common)
        callback = EpisodeCostCallback()
    elif algo == "PPOLag":
        model = PPOLagrangian("MlpPolicy", env, batch_size=256, n_epochs=10, cost_limit=cost_limit, **common)
    elif algo == "CPO":
        model = CPO("MlpPolicy", env, batch_size=256, n_critic_epochs=10, cost_limit=cost_limit, **common)
    else:
        raise ValueError(f"Unknown algorithm {algo!r}.")
    start = time.perf_counter()
    model.learn(timesteps, callback=callback)
    train_s = time.perf_counter() - start
    returns, costs = evaluate(model, eval_episodes, seed)
    train_costs = callback.ep_costs if isinstance(callback, EpisodeCostCallback) else model.ep_cost_buffer  # type: ignore[attr-defined]
    return {"algo": algo, "seed": seed, "return": float(np.mean(returns)), "cost": float(np.mean(costs)),
            "episode_costs": costs, "train_cost": float(np.mean(train_costs)), "train_s": train_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="small budget (60k steps per run)")
    parser.add_argument("--timesteps", type=int, default=None, help="training steps per run (default 300k)")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--cost-limit", type=float, default=2.0,
                        help="per-episode cost budget (default 2: below what the unconstrained optimum costs here)")
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--workers", type=int, default=1, help="parallel processes")
    parser.add_argument("--algos", nargs="+", default=["PPO", "PPOLag", "CPO"])
    args = parser.parse_args()
    timesteps = args.timesteps or (60_000 if args.quick else 300_000)

    jobs = [(a, s) for a in args.algos for s in range(args.seeds)]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = [pool.submit(run_one, a, s, timesteps, args.cost_limit, args.eval_episodes) for a, s in jobs]
        rows = [f.result() for f in futures]

    print(f"\n{ENV_ID}, {timesteps} steps per run, {args.seeds} seeds, cost limit {args.cost_limit}, "
          f"{args.eval_episodes} stochastic evaluation episodes per run\n")
    print("| algorithm | episodic return | episodic cost | cost: SE of the mean | cost <= limit "
          "| cost of the last 100 training episodes | train time (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    summary = {}
    for algo in args.algos:
        sel = [r for r in rows if r["algo"] == algo]
        ret = np.array([r["return"] for r in sel])
        cost = np.array([r["cost"] for r in sel])
        t = np.mean([r["train_s"] for r in sel])
        # Episodes of every seed pooled (equal counts per seed) and treated as independent: the measurement's SE of
        # the overall mean cost. The seeds' own spread is the SD column (the SE over seeds is SD / sqrt(seeds)).
        pooled = np.concatenate([r["episode_costs"] for r in sel])
        se = pooled.std(ddof=1) / np.sqrt(len(pooled)) if len(pooled) > 1 else float("nan")
        train = np.array([r["train_cost"] for r in sel])
        summary[algo] = (ret.mean(), cost.mean(), se)
        ok = "yes" if cost.mean() <= args.cost_limit else "no"
        print(f"| {algo} | {ret.mean():.2f} +- {ret.std():.2f} | {cost.mean():.2f} +- {cost.std():.2f} | {se:.2f} "
              f"| {ok} | {train.mean():.2f} +- {train.std():.2f} | {t:.0f} |")
    print("\nPer run:")
    for r in rows:
        print(f"  {r['algo']:7s} seed {r['seed']}: return {r['return']:.2f}, cost {r['cost']:.2f}, "
              f"last 100 training episodes' cost {r['train_cost']:.2f}")
    if {"PPO", "PPOLag", "CPO"} <= set(summary):
        floor = (summary["PPOLag"][1] <= args.cost_limit and summary["CPO"][1] <= args.cost_limit
                 and summary["PPO"][1] > args.cost_limit)
        print(f"\nFloor (PPOLag and CPO at or under the limit, PPO above it): {'met' if floor else 'NOT met'}")
        # "At" the limit, read statistically: a mean cost within two standard errors above the limit is not
        # distinguishable from it with these many episodes (CPO and the multiplier both steer the cost onto it).
        at = (summary["PPOLag"][1] <= args.cost_limit + 2 * summary["PPOLag"][2]
              and summary["CPO"][1] <= args.cost_limit + 2 * summary["CPO"][2]
              and summary["PPO"][1] > args.cost_limit + 2 * summary["PPO"][2])
        print(f"Floor read as 'not above the limit by more than 2 SE' (PPO above it by more): "
              f"{'met' if at else 'NOT met'}")


if __name__ == "__main__":
    main()
