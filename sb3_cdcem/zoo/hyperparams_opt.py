"""Optuna samplers and converters of the four algorithms (rl-zoo3's ``hyperparams_opt``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from torch import nn

if TYPE_CHECKING:
    import optuna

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
