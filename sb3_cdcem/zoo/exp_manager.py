"""``SafeExperimentManager``: rl-zoo3's experiment manager with cost-aware evaluation and a constrained objective."""

from __future__ import annotations

import os
import socket
from typing import TYPE_CHECKING, Any

from sb3_cdcem.common.callbacks import CostEvalCallback
from sb3_cdcem.zoo.utils import DEFAULT_COST_LIMIT, ZOO_ALGOS, default_config_path, require_zoo

if TYPE_CHECKING:
    import optuna


_MANAGER_CLASS: type | None = None


def safe_experiment_manager() -> type:
    """rl-zoo3's ``ExperimentManager`` subclass used by ``python -m sb3_cdcem.train``.

    It adds the keyword ``cost_limit`` (None: the ``cost_limit`` hyperparameter when the config has one, else
    :data:`DEFAULT_COST_LIMIT`), defaults ``config`` to :func:`default_config_path` for this package's
    algorithms, evaluates with :class:`~sb3_cdcem.common.callbacks.CostEvalCallback`, returns the trial's
    :func:`~sb3_cdcem.common.evaluation.constrained_score` from ``objective``; each trial carries its cost constraint
    (optuna's ``Trial.set_constraint``) so that the samplers know which trials kept the limit, and the pruner
    sees returns only (see :class:`~sb3_cdcem.zoo.callbacks.CostTrialEvalCallback`).

    :return: the class
    """
    global _MANAGER_CLASS
    if _MANAGER_CLASS is not None:
        return _MANAGER_CLASS
    require_zoo()
    import optuna
    from rl_zoo3.callbacks import SaveVecNormalizeCallback
    from rl_zoo3.exp_manager import ExperimentManager

    class SafeExperimentManager(ExperimentManager):
        """rl-zoo3's experiment manager with cost-aware evaluation and the constrained tuning objective."""

        def __init__(self, *args: Any, cost_limit: float | None = None, **kwargs: Any) -> None:
            algo = kwargs.get("algo", args[1] if len(args) > 1 else None)
            if kwargs.get("config") is None and algo in ZOO_ALGOS:
                kwargs["config"] = default_config_path(algo)
            super().__init__(*args, **kwargs)
            if cost_limit is not None and not cost_limit >= 0:
                raise ValueError(f"--cost-limit must be >= 0, got {cost_limit!r}.")
            self._cost_limit_arg = cost_limit
            self._config_cost_limit: float | None = None

        @property
        def cost_limit(self) -> float:
            """Cost limit of the evaluations and the tuning objective."""
            if self._cost_limit_arg is not None:
                return float(self._cost_limit_arg)
            if self._config_cost_limit is not None:
                return float(self._config_cost_limit)
            return DEFAULT_COST_LIMIT

        def _preprocess_hyperparams(self, hyperparams: dict[str, Any]) -> Any:
            self._config_cost_limit = hyperparams.get("cost_limit")
            return super()._preprocess_hyperparams(hyperparams)

        def create_callbacks(self) -> None:
            eval_freq, self.eval_freq = self.eval_freq, -1
            super().create_callbacks()  # progress bar and checkpoints
            self.eval_freq = eval_freq
            if self.eval_freq > 0 and not self.optimize_hyperparameters:
                self.eval_freq = max(self.eval_freq // self.n_envs, 1)
                self.callbacks.append(CostEvalCallback(
                    self.create_envs(self.n_eval_envs, eval_env=True),
                    cost_limit=self.cost_limit,
                    callback_on_new_best=SaveVecNormalizeCallback(save_freq=1, save_path=self.params_path),
                    best_model_save_path=self.save_path, n_eval_episodes=self.n_eval_episodes,
                    log_path=self.save_path, eval_freq=self.eval_freq, deterministic=self.deterministic_eval,
                ))

        def hyperparameters_optimization(self) -> None:
            try:
                super().hyperparameters_optimization()
            except ImportError as error:  # rl-zoo3 writes its CSV report with pandas, not a dependency of the zoo
                if "pandas" not in str(error):
                    raise
                print(f"The trials are stored, but rl-zoo3's report needs pandas ({error}); "
                      "pip install pandas to get report_*.csv / .pkl.")

        def objective(self, trial: optuna.Trial) -> float:
            limit = self.cost_limit
            stored = trial.study.user_attrs.get("objective_cost_limit")
            if stored is None:
                trial.study.set_user_attr("objective_cost_limit", limit)
            elif float(stored) != limit:
                raise ValueError(
                    f"Study {trial.study.study_name!r} ranks trials with cost limit {stored}, this worker uses "
                    f"{limit}: pass --cost-limit {stored} (or use another --study-name)."
                )
            trial.set_user_attr("cost_limit", limit)
            trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
            super().objective(trial)  # raises TrialPruned when pruned
            score = trial.user_attrs.get("constrained_score")
            if score is None:
                raise optuna.exceptions.TrialPruned("the trial was never evaluated (n_evaluations too small?)")
            return float(score)

    _MANAGER_CLASS = SafeExperimentManager
    return SafeExperimentManager
