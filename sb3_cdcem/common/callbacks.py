"""Callbacks: SB3's ``EvalCallback`` that also measures the episodic cost."""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecEnv, sync_envs_normalization

from sb3_cdcem.common.evaluation import EpisodeCostCounter, constrained_score


class CostEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` that also sums ``info["cost"]`` over each evaluation episode.

    Logs ``eval/mean_cost`` (and ``eval/std_cost``) beside ``eval/mean_reward``; ``evaluations.npz`` gets a
    ``costs`` array (``n_evaluations x n_eval_episodes``). With a ``cost_limit`` the best model is the one
    with the best :func:`constrained_score`, else the one with the best mean return.

    :param eval_env: the evaluation env
    :param cost_limit: budget on the episodic cost used to pick the best model (None: pick by return)
    :param kwargs: every argument of ``EvalCallback``
    """

    def __init__(self, eval_env: gym.Env | VecEnv, cost_limit: float | None = None, **kwargs: Any) -> None:
        super().__init__(eval_env, **kwargs)
        if cost_limit is not None and not cost_limit >= 0:
            raise ValueError(f"cost_limit must be >= 0 or None, got {cost_limit!r}.")
        self.cost_limit = cost_limit
        self.last_mean_cost = float("nan")
        self.last_score = -np.inf
        self.best_score = -np.inf
        self.evaluations_costs: list[list[float]] = []
        self._cost_counter = EpisodeCostCounter(self.eval_env.num_envs)

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        self._cost_counter(locals_, globals_)

    def evaluate(self) -> tuple[float, float]:
        """Run the evaluation episodes, log and store the results.

        :return: mean return and mean episodic cost
        """
        if self.model.get_vec_normalize_env() is not None:
            sync_envs_normalization(self.training_env, self.eval_env)
        self._is_success_buffer = []
        self._cost_counter = EpisodeCostCounter(self.eval_env.num_envs)
        rewards, lengths = evaluate_policy(
            self.model, self.eval_env, n_eval_episodes=self.n_eval_episodes, render=self.render,
            deterministic=self.deterministic, return_episode_rewards=True, warn=self.warn,
            callback=self._log_success_callback,
        )
        rewards_arr = np.asarray(rewards, dtype=np.float64)
        costs_arr = np.asarray(self._cost_counter.episode_costs, dtype=np.float64)
        mean_reward, mean_cost = float(rewards_arr.mean()), float(costs_arr.mean()) if costs_arr.size else 0.0
        self.last_mean_reward, self.last_mean_cost = mean_reward, mean_cost
        if self.log_path is not None:
            self.evaluations_timesteps.append(self.num_timesteps)
            self.evaluations_results.append(list(rewards_arr))
            self.evaluations_length.append(list(lengths))  # type: ignore[arg-type]
            self.evaluations_costs.append(list(costs_arr))
            extra: dict[str, Any] = {}
            if self._is_success_buffer:
                self.evaluations_successes.append(self._is_success_buffer)
                extra["successes"] = self.evaluations_successes
            np.savez(self.log_path, timesteps=self.evaluations_timesteps, results=self.evaluations_results,
                     ep_lengths=self.evaluations_length, costs=self.evaluations_costs, **extra)
        if self.verbose >= 1:
            print(f"Eval num_timesteps={self.num_timesteps}, episode_reward={mean_reward:.2f} "
                  f"+/- {rewards_arr.std():.2f}, episode_cost={mean_cost:.2f} +/- {costs_arr.std():.2f}")
        self.logger.record("eval/mean_reward", mean_reward)
        self.logger.record("eval/mean_cost", mean_cost)
        self.logger.record("eval/std_cost", float(costs_arr.std()) if costs_arr.size else 0.0)
        self.logger.record("eval/mean_ep_length", float(np.mean(lengths)))
        if self._is_success_buffer:
            self.logger.record("eval/success_rate", float(np.mean(self._is_success_buffer)))
        if self.cost_limit is not None:
            self.logger.record("eval/constrained_score", constrained_score(mean_reward, mean_cost, self.cost_limit))
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)
        return mean_reward, mean_cost

    def _on_step(self) -> bool:
        if self.eval_freq <= 0 or self.n_calls % self.eval_freq != 0:
            return True
        mean_reward, mean_cost = self.evaluate()
        score = mean_reward if self.cost_limit is None else constrained_score(mean_reward, mean_cost, self.cost_limit)
        self.last_score = score
        continue_training = True
        if score > self.best_score:
            if self.verbose >= 1:
                print("New best evaluation" + (" (constrained score)" if self.cost_limit is not None else ""))
            if self.best_model_save_path is not None:
                self.model.save(os.path.join(self.best_model_save_path, "best_model"))
            self.best_score = score
            self.best_mean_reward = max(self.best_mean_reward, mean_reward)
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        if self.callback is not None:
            continue_training = continue_training and self._on_event()
        return continue_training
