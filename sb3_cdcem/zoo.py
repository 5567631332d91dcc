"""rl-baselines3-zoo (rl-zoo3) integration of sb3-cdcem.

What this module adds to rl-zoo3 (``pip install sb3-cdcem[zoo]``):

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

from __future__ import annotations

import importlib
import os
import socket
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, sync_envs_normalization
from torch import nn

import sb3_cdcem.envs  # noqa: F401  (registers the env ids)

if TYPE_CHECKING:
    import optuna

#: rl-zoo3 names (``--algo``) of this package's algorithms and their classes in :mod:`sb3_cdcem`.
ZOO_ALGOS: dict[str, str] = {
    "mpc_cdcem": "MPCCDCEM",
    "mpc_cem": "MPCCEM",
    "cpo": "CPO",
    "ppo_lagrangian": "PPOLagrangian",
}

#: Trials whose mean evaluation cost exceeds the limit score ``-INFEASIBLE_OFFSET - excess``.
INFEASIBLE_OFFSET = 1e9

#: Cost limit of the tuning objective when neither ``--cost-limit`` nor a ``cost_limit`` hyperparameter is given
#: (OmniSafe's default budget on the episodic cost).
DEFAULT_COST_LIMIT = 25.0

ZOO_INSTALL_MESSAGE = (
    "This command needs rl-zoo3 and optuna, the optional 'zoo' extra of sb3-cdcem. "
    "Install them with:  pip install 'sb3-cdcem[zoo]'   (or: pip install rl_zoo3 optuna pyyaml)"
)


def zoo_available() -> bool:
    """Whether rl-zoo3, optuna and PyYAML can be imported."""
    try:
        import optuna  # noqa: F401
        import rl_zoo3  # noqa: F401
        import yaml  # noqa: F401
    except ImportError:
        return False
    return True


def require_zoo() -> None:
    """Exit with an installation hint when the ``zoo`` extra is missing.

    :raises SystemExit: with :data:`ZOO_INSTALL_MESSAGE` when rl-zoo3, optuna or PyYAML is missing
    """
    if not zoo_available():
        raise SystemExit(ZOO_INSTALL_MESSAGE)


def algorithm_class(algo: str) -> type:
    """The class of an rl-zoo3 algorithm name of this package.

    :param algo: one of :data:`ZOO_ALGOS` (``"mpc_cdcem"``, ``"mpc_cem"``, ``"cpo"``, ``"ppo_lagrangian"``)
    :return: the algorithm class
    """
    if algo not in ZOO_ALGOS:
        raise ValueError(f"Unknown sb3-cdcem algorithm {algo!r}; use one of {sorted(ZOO_ALGOS)}.")
    import sb3_cdcem

    return getattr(sb3_cdcem, ZOO_ALGOS[algo])


def default_config_path(algo: str) -> str:
    """The package's rl-zoo3 YAML of an algorithm.

    Looked up in ``sb3_cdcem/rl_zoo_configs/`` (an installed package holding them as package data), then in
    ``rl_zoo_configs/`` at the top of the source tree.

    :param algo: one of :data:`ZOO_ALGOS`
    :return: path of ``<algo>.yml``
    :raises ValueError: when the algorithm is unknown or no YAML was found
    """
    if algo not in ZOO_ALGOS:
        raise ValueError(f"Unknown sb3-cdcem algorithm {algo!r}; use one of {sorted(ZOO_ALGOS)}.")
    here = Path(__file__).resolve().parent
    candidates = [here / "rl_zoo_configs" / f"{algo}.yml", here.parent / "rl_zoo_configs" / f"{algo}.yml"]
    for path in candidates:
        if path.is_file():
            return str(path)
    raise ValueError(
        f"No rl-zoo3 config for {algo!r} (looked in {', '.join(str(p) for p in candidates)}); "
        "pass one with --conf-file."
    )


# ---------------------------------------------------------------------- the constrained objective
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


# ---------------------------------------------------------------------- env construction
class EpisodeCostInfo(gym.Wrapper):
    """Sums ``info["cost"]`` over an episode and puts the sum in ``info["episode_cost"]`` at its last step.

    Wrapped inside SB3's ``Monitor`` with ``info_keywords=("episode_cost",)`` it gives monitor CSVs an
    episodic-cost column. A step without ``info["cost"]`` counts as cost 0.

    :param env: the environment
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._episode_cost = 0.0

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._episode_cost = 0.0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._episode_cost += float(info.get("cost", 0.0))
        if terminated or truncated:
            info = dict(info)
            info["episode_cost"] = self._episode_cost
        return obs, reward, terminated, truncated, info


def _import_env_modules() -> None:
    """Registers this package's env ids (in ``SubprocVecEnv`` workers the thunk runs this first)."""
    importlib.import_module("sb3_cdcem.envs")


def make_cost_vec_env(
    env_id: str | Callable[..., gym.Env],
    n_envs: int = 1,
    seed: int | None = None,
    start_index: int = 0,
    monitor_dir: str | None = None,
    wrapper_class: Callable[..., gym.Env] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    vec_env_cls: type[VecEnv] | None = None,
    vec_env_kwargs: dict[str, Any] | None = None,
    monitor_kwargs: dict[str, Any] | None = None,
    wrapper_kwargs: dict[str, Any] | None = None,
) -> VecEnv:
    """``make_vec_env`` with the same arguments as stable-baselines3's, building ``Monitor(EpisodeCostInfo(env))``.

    Monitor files (``<monitor_dir>/<rank>.monitor.csv``) get an ``episode_cost`` column. Each env's thunk
    imports :mod:`sb3_cdcem.envs` first, so env ids of this package resolve in subprocess workers.

    :param env_id: a registered id or a callable returning an env
    :param n_envs: number of envs
    :param seed: base seed (env ``rank`` gets ``seed + rank`` for its action space, the VecEnv is seeded with it)
    :param start_index: rank of the first env
    :param monitor_dir: folder of the monitor CSVs (None: no file)
    :param wrapper_class: wrapper applied outside the Monitor
    :param env_kwargs: keyword arguments of the env
    :param vec_env_cls: ``DummyVecEnv`` (default) or ``SubprocVecEnv``
    :param vec_env_kwargs: keyword arguments of the VecEnv class
    :param monitor_kwargs: keyword arguments of ``Monitor``
    :param wrapper_kwargs: keyword arguments of ``wrapper_class``
    :return: the VecEnv
    """
    env_kwargs = dict(env_kwargs or {})
    monitor_kwargs = dict(monitor_kwargs or {})
    keywords = tuple(monitor_kwargs.pop("info_keywords", ()))
    if "episode_cost" not in keywords:
        keywords = (*keywords, "episode_cost")
    wrapper_kwargs = dict(wrapper_kwargs or {})

    def thunk(rank: int) -> Callable[[], gym.Env]:
        def _init() -> gym.Env:
            _import_env_modules()
            if isinstance(env_id, str):
                env = gym.make(env_id, **env_kwargs)
            else:
                env = env_id(**env_kwargs)
            if seed is not None:
                env.action_space.seed(seed + rank)
            path = os.path.join(monitor_dir, str(rank)) if monitor_dir is not None else None
            if path is not None:
                os.makedirs(monitor_dir, exist_ok=True)  # type: ignore[arg-type]
            env = Monitor(EpisodeCostInfo(env), filename=path, info_keywords=keywords, **monitor_kwargs)
            if wrapper_class is not None:
                env = wrapper_class(env, **wrapper_kwargs)
            return env

        return _init

    cls: Any = vec_env_cls or DummyVecEnv
    vec_env = cls([thunk(start_index + i) for i in range(n_envs)], **(vec_env_kwargs or {}))
    vec_env.seed(seed)
    return vec_env


# ---------------------------------------------------------------------- evaluation
class EpisodeCostCounter:
    """Callback of ``evaluate_policy`` that sums ``info["cost"]`` over each evaluated episode.

    :param n_envs: number of envs of the evaluated VecEnv
    """

    def __init__(self, n_envs: int) -> None:
        self.running = np.zeros(n_envs)
        self.episode_costs: list[float] = []

    def __call__(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        i = int(locals_["i"])
        self.running[i] += float(locals_["info"].get("cost", 0.0))
        if locals_["done"]:
            self.episode_costs.append(float(self.running[i]))
            self.running[i] = 0.0


def evaluate_with_cost(model: Any, env: VecEnv, n_eval_episodes: int = 5, deterministic: bool = True
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run ``n_eval_episodes`` episodes with SB3's ``evaluate_policy`` and sum their costs too.

    :param model: anything with SB3's ``predict``
    :param env: the VecEnv (Monitor-wrapped envs give the true episode returns)
    :param n_eval_episodes: number of episodes
    :param deterministic: deterministic actions
    :return: returns, episodic costs and lengths, each of shape ``(n_eval_episodes,)``
    """
    counter = EpisodeCostCounter(env.num_envs)
    rewards, lengths = evaluate_policy(model, env, n_eval_episodes=n_eval_episodes, deterministic=deterministic,
                                       return_episode_rewards=True, callback=counter)
    return (np.asarray(rewards, dtype=np.float64), np.asarray(counter.episode_costs, dtype=np.float64),
            np.asarray(lengths, dtype=np.int64))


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


class CostTrialEvalCallback(CostEvalCallback):
    """Evaluation of an optuna trial: reports the constrained score and prunes (rl-zoo3's ``TrialEvalCallback``).

    The cost limit is read from the trial's user attribute ``"cost_limit"`` (set by the objective of
    :func:`safe_experiment_manager`), else ``cost_limit``, else the episodic return alone is reported.
    Every evaluation stores ``mean_reward``, ``mean_cost``, ``feasible`` and ``constrained_score`` as user
    attributes of the trial.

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
        self.trial.set_user_attr("constrained_score", self.last_score)
        self.trial.report(self.last_score, self.eval_idx)
        if self.trial.should_prune():
            self.is_pruned = True
            return False
        return True


# ---------------------------------------------------------------------- samplers
# A sampler draws raw optuna parameters and returns constructor arguments through its converter
# (rl-zoo3's convention: the converter also turns a stored trial's params back into arguments for
# ``--trial-id``). Samplers tune the algorithmic knobs; compute budgets (planner samples, iterations,
# horizon, model epochs) stay those of the YAML / ``-params``, and ``cost_limit`` is never tuned (it
# defines the problem).

_NET_ARCHS = {
    "small": {"pi": [64, 64], "vf": [64, 64]},
    "medium": {"pi": [256, 256], "vf": [256, 256]},
}
_ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}


def convert_mpc_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """Constructor arguments of MPCCDCEM / MPCCEM from sampled parameters (``one_minus_gamma`` -> ``gamma``)."""
    params = dict(sampled)
    if "one_minus_gamma" in params:
        params["gamma"] = 1.0 - params.pop("one_minus_gamma")
    return params


def _sample_mpc_common(trial: optuna.Trial) -> dict[str, Any]:
    """The planner knobs both MPC samplers tune: momentum, initial std and discount."""
    return {
        "momentum": trial.suggest_float("momentum", 0.0, 0.5),
        "init_std": trial.suggest_float("init_std", 0.1, 1.0),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 1e-3, 0.1, log=True),
    }


def sample_mpc_cdcem_params(trial: optuna.Trial, n_actions: int, n_envs: int,
                            additional_args: dict[str, Any]) -> dict[str, Any]:
    """MPC-CDCEM: the opinion-pool weight, LML temperature, feasibility threshold, planner and decoder knobs.

    :param trial: the optuna trial
    :param n_actions: action dimension (unused)
    :param n_envs: number of envs (unused)
    :param additional_args: rl-zoo3's extra arguments (unused)
    :return: constructor arguments
    """
    sampled = {
        "alpha": trial.suggest_float("alpha", 0.0, 1.0),
        "kappa": trial.suggest_float("kappa", 0.1, 10.0, log=True),
        "cost_threshold": trial.suggest_float("cost_threshold", 0.01, 1.0, log=True),
        **_sample_mpc_common(trial),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True),
        "decoder_cost_weight": trial.suggest_float("decoder_cost_weight", 0.1, 10.0, log=True),
    }
    return convert_mpc_params(sampled)


def sample_mpc_cem_params(trial: optuna.Trial, n_actions: int, n_envs: int,
                          additional_args: dict[str, Any]) -> dict[str, Any]:
    """MPC-CEM: momentum, initial std, discount and particle propagation of the PETS planner.

    :param trial: the optuna trial
    :param n_actions: action dimension (unused)
    :param n_envs: number of envs (unused)
    :param additional_args: rl-zoo3's extra arguments (unused)
    :return: constructor arguments
    """
    sampled = {
        **_sample_mpc_common(trial),
        "propagation": trial.suggest_categorical("propagation", ["ts1", "tsinf", "expectation"]),
    }
    return convert_mpc_params(sampled)


def convert_onpolicy_constrained_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """Constructor arguments of CPO / PPOLagrangian from sampled parameters.

    ``one_minus_gamma``, ``one_minus_gae_lambda`` -> ``gamma``, ``gae_lambda``; ``n_steps_pow``, ``batch_size_pow``
    -> powers of two (``batch_size`` capped at ``n_steps``); ``net_arch``, ``activation_fn`` names ->
    ``policy_kwargs``; ``lagrange_lr`` -> ``lagrange_kwargs={"lr": ...}``.
    """
    params = dict(sampled)
    params["gamma"] = 1.0 - params.pop("one_minus_gamma")
    params["gae_lambda"] = 1.0 - params.pop("one_minus_gae_lambda")
    params["n_steps"] = 2 ** int(params.pop("n_steps_pow"))
    params["batch_size"] = min(2 ** int(params.pop("batch_size_pow")), params["n_steps"])
    params["policy_kwargs"] = {
        "net_arch": _NET_ARCHS[params.pop("net_arch")],
        "activation_fn": _ACTIVATIONS[params.pop("activation_fn")],
    }
    if "lagrange_lr" in params:
        params["lagrange_kwargs"] = {"lr": params.pop("lagrange_lr")}
    return params


def _sample_onpolicy_common(trial: optuna.Trial) -> dict[str, Any]:
    return {
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 1e-4, 0.03, log=True),
        "one_minus_gae_lambda": trial.suggest_float("one_minus_gae_lambda", 1e-3, 0.1, log=True),
        "net_arch": trial.suggest_categorical("net_arch", list(_NET_ARCHS)),
        "activation_fn": trial.suggest_categorical("activation_fn", list(_ACTIVATIONS)),
    }


def sample_ppo_lagrangian_params(trial: optuna.Trial, n_actions: int, n_envs: int,
                                 additional_args: dict[str, Any]) -> dict[str, Any]:
    """PPO-Lagrangian: PPO's knobs and the multiplier's learning rate (``cost_limit`` is not tuned).

    :param trial: the optuna trial
    :param n_actions: action dimension (unused)
    :param n_envs: number of envs (unused)
    :param additional_args: rl-zoo3's extra arguments (unused)
    :return: constructor arguments
    """
    sampled = {
        **_sample_onpolicy_common(trial),
        "n_steps_pow": trial.suggest_int("n_steps_pow", 6, 12),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 5, 9),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 3e-3, log=True),
        "ent_coef": trial.suggest_float("ent_coef", 1e-8, 1e-2, log=True),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
        "n_epochs": trial.suggest_categorical("n_epochs", [5, 10, 20]),
        "max_grad_norm": trial.suggest_float("max_grad_norm", 0.3, 2.0),
        "lagrange_lr": trial.suggest_float("lagrange_lr", 1e-3, 0.1, log=True),
    }
    return convert_onpolicy_constrained_params(sampled)


def sample_cpo_params(trial: optuna.Trial, n_actions: int, n_envs: int,
                      additional_args: dict[str, Any]) -> dict[str, Any]:
    """CPO: trust region, conjugate-gradient damping, rollout length and critic fitting (``cost_limit`` is not tuned).

    :param trial: the optuna trial
    :param n_actions: action dimension (unused)
    :param n_envs: number of envs (unused)
    :param additional_args: rl-zoo3's extra arguments (unused)
    :return: constructor arguments
    """
    sampled = {
        **_sample_onpolicy_common(trial),
        "n_steps_pow": trial.suggest_int("n_steps_pow", 8, 12),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 5, 8),
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "target_kl": trial.suggest_float("target_kl", 3e-3, 5e-2, log=True),
        "cg_damping": trial.suggest_float("cg_damping", 1e-2, 0.5, log=True),
        "n_critic_epochs": trial.suggest_categorical("n_critic_epochs", [5, 10, 20]),
    }
    return convert_onpolicy_constrained_params(sampled)


SAMPLERS: dict[str, Callable[..., dict[str, Any]]] = {
    "mpc_cdcem": sample_mpc_cdcem_params,
    "mpc_cem": sample_mpc_cem_params,
    "cpo": sample_cpo_params,
    "ppo_lagrangian": sample_ppo_lagrangian_params,
}
CONVERTERS: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "mpc_cdcem": convert_mpc_params,
    "mpc_cem": convert_mpc_params,
    "cpo": convert_onpolicy_constrained_params,
    "ppo_lagrangian": convert_onpolicy_constrained_params,
}


# ---------------------------------------------------------------------- rl-zoo3 hooks
def register_with_zoo() -> None:
    """Register this package with rl-zoo3 (idempotent).

    - ``rl_zoo3.utils.ALGOS[name]`` for every name of :data:`ZOO_ALGOS` (``--algo`` choices are built from it);
    - ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` / ``HYPERPARAMS_CONVERTER`` (``-optimize``, ``--trial-id``);
    - ``rl_zoo3.exp_manager.make_vec_env`` := :func:`make_cost_vec_env` (episodic cost in monitor files, env
      registration in subprocess workers) and ``rl_zoo3.exp_manager.TrialEvalCallback`` :=
      :class:`CostTrialEvalCallback` (the constrained objective; identical to rl-zoo3's when no cost limit is set).
    """
    require_zoo()
    import rl_zoo3.exp_manager as exp_manager
    import rl_zoo3.hyperparams_opt as hyperparams_opt
    import rl_zoo3.utils as zoo_utils

    for name in ZOO_ALGOS:
        zoo_utils.ALGOS[name] = algorithm_class(name)  # type: ignore[assignment]
        hyperparams_opt.HYPERPARAMS_SAMPLER[name] = SAMPLERS[name]
        hyperparams_opt.HYPERPARAMS_CONVERTER[name] = CONVERTERS[name]  # type: ignore[assignment]
    exp_manager.make_vec_env = make_cost_vec_env  # type: ignore[assignment]
    exp_manager.TrialEvalCallback = CostTrialEvalCallback  # type: ignore[misc, assignment]


_MANAGER_CLASS: type | None = None


def safe_experiment_manager() -> type:
    """rl-zoo3's ``ExperimentManager`` subclass used by ``python -m sb3_cdcem.train``.

    It adds the keyword ``cost_limit`` (None: the ``cost_limit`` hyperparameter when the config has one, else
    :data:`DEFAULT_COST_LIMIT`), defaults ``config`` to :func:`default_config_path` for this package's
    algorithms, evaluates with :class:`CostEvalCallback`, and returns the trial's :func:`constrained_score`
    from ``objective``.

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


__all__ = [
    "CONVERTERS", "DEFAULT_COST_LIMIT", "INFEASIBLE_OFFSET", "SAMPLERS", "ZOO_ALGOS", "ZOO_INSTALL_MESSAGE",
    "CostEvalCallback", "CostTrialEvalCallback", "EpisodeCostCounter", "EpisodeCostInfo",
    "evaluate_with_cost", "algorithm_class",
    "constrained_score", "default_config_path", "make_cost_vec_env", "register_with_zoo", "require_zoo",
    "safe_experiment_manager", "zoo_available",
]
