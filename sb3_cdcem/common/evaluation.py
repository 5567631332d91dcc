"""Evaluation with the cost: episode returns and episodic costs, and the constrained score that ranks them."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecEnv

from sb3_cdcem.common.cost_signal import cost_from_info
from sb3_cdcem.common.monitor import EpisodeCostTracker

#: Trials whose mean evaluation cost exceeds the limit score ``-INFEASIBLE_OFFSET - excess``.
INFEASIBLE_OFFSET = 1e9


def constrained_score(mean_reward: float, mean_cost: float, cost_limit: float) -> float:
    """Scalar that ranks evaluations by return among feasible ones, every infeasible one below.

    ``score = mean_reward`` when ``mean_cost <= cost_limit``, else ``-INFEASIBLE_OFFSET - (mean_cost - cost_limit)``.
    The rule is monotone: a feasible evaluation beats every infeasible one (for returns above
    ``-INFEASIBLE_OFFSET``), feasible ones are ordered by return, infeasible ones by how far they exceed
    the limit (the return does not matter until the constraint holds). A NaN return or cost scores
    ``-2 * INFEASIBLE_OFFSET``, below every other evaluation.

    :param mean_reward: mean evaluation return
    :param mean_cost: mean evaluation episodic cost
    :param cost_limit: budget on the episodic cost (>= 0)
    :return: the score (larger is better)
    """
    if not cost_limit >= 0:
        raise ValueError(f"cost_limit must be a number >= 0, got {cost_limit!r}.")
    if not (np.isfinite(mean_reward) and np.isfinite(mean_cost)):
        return -2.0 * INFEASIBLE_OFFSET
    if mean_cost <= cost_limit:
        return float(mean_reward)
    return -INFEASIBLE_OFFSET - float(mean_cost - cost_limit)


class EpisodeCostCounter:
    """Callback of ``evaluate_policy`` that sums ``info["cost"]`` over each evaluated episode.

    A step without a valid ``info["cost"]`` raises the same ``ValueError`` as training
    (:func:`sb3_cdcem.common.cost_signal.cost_from_info`).

    :param n_envs: number of envs of the evaluated VecEnv
    """

    def __init__(self, n_envs: int) -> None:
        self.tracker = EpisodeCostTracker(n_envs)
        self.episode_costs: list[float] = []

    def __call__(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        i = int(locals_["i"])
        finished = self.tracker.update_one(i, cost_from_info(locals_["info"], i), bool(locals_["done"]))
        if finished is not None:
            self.episode_costs.append(finished)


def evaluate_with_cost(
    model: Any,
    env: VecEnv,
    n_eval_episodes: int = 5,
    deterministic: bool = True,
    progress_bar: bool = False,
    render: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run ``n_eval_episodes`` episodes with SB3's ``evaluate_policy`` and sum their costs too.

    :param model: anything with SB3's ``predict``
    :param env: the VecEnv (Monitor-wrapped envs give the true episode returns)
    :param n_eval_episodes: number of episodes
    :param deterministic: deterministic actions
    :param progress_bar: show a tqdm bar of the steps, with the episodes finished (an MPC agent plans every step)
    :param render: call ``env.render()`` at every step (an env made with ``render_mode="human"``)
    :return: returns, episodic costs and lengths, each of shape ``(n_eval_episodes,)``
    """
    counter = EpisodeCostCounter(env.num_envs)
    callback: Any = counter
    bar = None
    if progress_bar:
        from tqdm import tqdm

        bar = tqdm(desc="evaluating", unit="step", postfix={"episodes": f"0/{n_eval_episodes}"})

        def callback(locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
            counter(locals_, globals_)
            assert bar is not None
            bar.update(1)
            if locals_["done"]:
                bar.set_postfix(episodes=f"{len(counter.episode_costs)}/{n_eval_episodes}")

    try:
        rewards, lengths = evaluate_policy(model, env, n_eval_episodes=n_eval_episodes, deterministic=deterministic,
                                           render=render, return_episode_rewards=True, callback=callback)
    finally:
        if bar is not None:
            bar.close()
    return (np.asarray(rewards, dtype=np.float64), np.asarray(counter.episode_costs, dtype=np.float64),
            np.asarray(lengths, dtype=np.int64))
