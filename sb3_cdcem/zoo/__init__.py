"""rl-baselines3-zoo (rl-zoo3) integration of sb3-cdcem.

What this package adds to rl-zoo3 (``pip install sb3-cdcem[zoo]``):

- :func:`register_with_zoo` puts the package's algorithms in ``rl_zoo3.utils.ALGOS`` and their
  samplers in ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` / ``HYPERPARAMS_CONVERTER``.
- :func:`make_cost_vec_env` replaces ``make_vec_env`` inside ``rl_zoo3.exp_manager``: every env is built
  as ``Monitor(EpisodeCostInfo(env))``, so monitor CSVs get an ``episode_cost`` column, and the env
  modules are imported (and registered) in ``SubprocVecEnv`` workers too.
- :class:`CostEvalCallback` logs ``eval/mean_cost`` beside ``eval/mean_reward``;
  :class:`CostTrialEvalCallback` reports the constrained score of :func:`constrained_score` to optuna.
- :func:`safe_experiment_manager` returns an ``ExperimentManager`` subclass whose default config is the
  package's YAML, whose evaluation callback is :class:`CostEvalCallback`, and whose objective ranks
  trials with :func:`constrained_score`.

Nothing here imports rl-zoo3 at module import: the wrapper, the callbacks, the score and the samplers
work with stable-baselines3 and optuna alone.
"""

from sb3_cdcem.zoo.callbacks import CostTrialEvalCallback
from sb3_cdcem.zoo.exp_manager import safe_experiment_manager
from sb3_cdcem.zoo.hyperparams_opt import CONVERTERS, SAMPLERS
from sb3_cdcem.zoo.utils import (
    DEFAULT_COST_LIMIT,
    ZOO_ALGOS,
    ZOO_INSTALL_MESSAGE,
    algorithm_class,
    default_config_path,
    register_with_zoo,
    require_zoo,
    zoo_available,
)

__all__ = [
    "CONVERTERS",
    "DEFAULT_COST_LIMIT",
    "SAMPLERS",
    "ZOO_ALGOS",
    "ZOO_INSTALL_MESSAGE",
    "CostTrialEvalCallback",
    "algorithm_class",
    "default_config_path",
    "register_with_zoo",
    "require_zoo",
    "safe_experiment_manager",
    "zoo_available",
]
