"""rl-zoo3's trial-evaluation callback with the constrained score (optuna pruning)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from stable_baselines3.common.vec_env import VecEnv

from sb3_cdcem.common.callbacks import CostEvalCallback

if TYPE_CHECKING:
    import optuna


class CostTrialEvalCallback(CostEvalCallback):
    """Evaluation of an optuna trial (rl-zoo3's ``TrialEvalCallback``): stores return and cost, and prunes on return.

    The cost limit is read from the trial's user attribute ``"cost_limit"`` (set by the objective of
    :func:`~sb3_cdcem.zoo.exp_manager.safe_experiment_manager`), else ``cost_limit``. Every evaluation stores
    ``mean_reward``, ``mean_cost``, ``feasible`` and ``constrained_score`` as user attributes of the trial.

    The pruner sees the mean **return** of each evaluation (``trial.report``), not the constrained score: a
    Lagrangian method is typically above the cost limit early in training, and a score that puts every
    infeasible evaluation below every feasible one would prune it for that alone. Feasibility reaches the
    samplers as the trial's constraint ``"cost" = mean_cost - cost_limit`` (optuna's ``Trial.set_constraint``,
    feasible when ``<= 0``; TPE, GP and NSGA-II samplers use it), updated at every evaluation, and the objective
    through the final constrained score.

    :param eval_env: the evaluation env
    :param trial: the optuna trial
    :param n_eval_episodes: episodes per evaluation
    :param eval_freq: evaluate every ``eval_freq`` callback calls
    :param deterministic: deterministic actions
    :param verbose: verbosity
    :param best_model_save_path: where to save the trial's best model (None: not saved)
    :param log_path: where to write ``evaluations.npz`` (None: not written)
    :param cost_limit: fallback cost limit
    """

    def __init__(self, eval_env: VecEnv, trial: optuna.Trial, n_eval_episodes: int = 5, eval_freq: int = 10000,
                 deterministic: bool = True, verbose: int = 0, best_model_save_path: str | None = None,
                 log_path: str | None = None, cost_limit: float | None = None) -> None:
        limit = trial.user_attrs.get("cost_limit", cost_limit)
        super().__init__(eval_env, cost_limit=None if limit is None else float(limit), n_eval_episodes=n_eval_episodes,
                         eval_freq=eval_freq, deterministic=deterministic, verbose=verbose,
                         best_model_save_path=best_model_save_path, log_path=log_path)
        self.trial = trial
        self.eval_idx = 0
        self.is_pruned = False

    def _on_step(self) -> bool:
        if self.eval_freq <= 0 or self.n_calls % self.eval_freq != 0:
            return True
        super()._on_step()
        self.eval_idx += 1
        self.trial.set_user_attr("mean_reward", self.last_mean_reward)
        self.trial.set_user_attr("mean_cost", self.last_mean_cost)
        if self.cost_limit is not None:
            self.trial.set_user_attr("feasible", bool(self.last_mean_cost <= self.cost_limit))
            if self.last_mean_cost == self.last_mean_cost:  # optuna refuses a NaN constraint
                self.trial.set_constraint("cost", self.last_mean_cost - self.cost_limit)
        self.trial.set_user_attr("constrained_score", self.last_score)
        self.trial.report(self.last_mean_reward, self.eval_idx)
        if self.trial.should_prune():
            self.is_pruned = True
            return False
        return True
