"""The cost-signal contract and checks of inputs shared by every algorithm.

Every environment used with sb3-cdcem returns the gymnasium 5-tuple and stores the
per-step constraint cost in ``info["cost"]`` (a float, ``0.0`` when safe).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
from gymnasium import spaces

COST_KEY = "cost"

_MISSING_COST_FIX = (
    "Every sb3-cdcem algorithm needs the constraint cost of each step in info['cost']. "
    "Wrap your environment: use sb3_cdcem.envs.wrappers.SafetyGymnasiumAdapter for a "
    "Safety-Gymnasium-style env whose step returns (obs, reward, cost, terminated, truncated, info), "
    "or sb3_cdcem.envs.wrappers.CostFunctionWrapper(env, cost_fn) to compute a cost from "
    "(obs, action, next_obs, info)."
)


def cost_from_info(info: dict[str, Any], env_index: int | None = None) -> float:
    """Read the cost of one step from its ``info`` dict.

    :param info: the step's info
    :param env_index: the env's index in a VecEnv (for the message), or None
    :return: the cost, a finite float
    :raises ValueError: when ``info["cost"]`` is missing, not a scalar number, or not finite
    """
    where = "" if env_index is None else f" (env index {env_index})"
    if COST_KEY not in info:
        raise ValueError(
            f"The environment gave no info['cost']{where}; info keys: {sorted(info)}. " + _MISSING_COST_FIX
        )
    raw = info[COST_KEY]
    if isinstance(raw, (str, bytes)) or np.ndim(raw) != 0 and np.size(raw) != 1:
        raise ValueError(
            f"info['cost']{where} must be one number per step, got {raw!r} ({type(raw).__name__}, "
            f"shape {np.shape(raw)}). Return the step's constraint cost as a float (0.0 when safe)."
        )
    try:
        cost = float(np.asarray(raw).reshape(()))
    except (TypeError, ValueError) as error:
        raise ValueError(f"info['cost']{where} must be a number, got {raw!r}: {error}.") from None
    if not np.isfinite(cost):
        raise ValueError(f"info['cost']{where} must be finite, got {cost}. Check the environment's cost signal.")
    return cost


def costs_from_infos(infos: Sequence[dict[str, Any]]) -> np.ndarray:
    """Read the per-step costs of a VecEnv step.

    :param infos: the ``infos`` list returned by ``VecEnv.step`` (one dict per env)
    :return: float32 array of shape ``(n_envs,)``
    :raises ValueError: when an info dict has no valid ``"cost"`` (see :func:`cost_from_info`)
    """
    return np.array([cost_from_info(info, i) for i, info in enumerate(infos)], dtype=np.float32).reshape(len(infos))


def check_step_signals(rewards: np.ndarray, infos: Sequence[dict[str, Any]], where: str, refused: str) -> np.ndarray:
    """Refuse a non-finite reward or a bad ``info["cost"]`` at the step where it arrives; return the costs.

    Every training loop calls it on each VecEnv step, before the step is stored or learned from.

    :param rewards: the step's rewards, ``n_envs``
    :param infos: the step's info dicts, ``n_envs``
    :param where: the algorithm and step for the message, e.g. ``"CPO at num_timesteps=24"``
    :param refused: what the step was kept out of, e.g. ``"the rollout buffer"``
    :return: the step's costs, float32 ``(n_envs,)``
    :raises ValueError: naming ``where``, the env index and the value
    """
    r = np.asarray(rewards, dtype=np.float64).reshape(-1)
    bad = np.flatnonzero(~np.isfinite(r))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{where}, env index {i}: the environment returned a non-finite reward ({r[i]}). It was refused before "
            f"entering {refused}. Check the environment's reward (stable_baselines3.common.vec_env.VecCheckNan "
            "finds the step that produces it)."
        )
    costs = np.empty(len(infos), dtype=np.float32)
    for i, info in enumerate(infos):  # one dict per env
        try:
            costs[i] = cost_from_info(info, i)
        except ValueError as error:
            raise ValueError(
                f"{where}, env index {i}: bad info['cost'], refused before entering {refused}: {error}"
            ) from None
    return costs


@contextmanager
def explain_step_errors(algo: str) -> Iterator[None]:
    """Turn the unpacking error of an env whose ``step`` is not gymnasium's 5-tuple into one that says the fix.

    Wrap the ``env.step`` calls of a training or evaluation loop in it. A Safety-Gymnasium env returns
    ``(obs, reward, cost, terminated, truncated, info)``; SB3 unpacks five values and fails with
    ``too many values to unpack``.

    :param algo: the algorithm's name, used in the message
    """
    try:
        yield
    except ValueError as error:
        if "values to unpack (expected 5" not in str(error):
            raise
        raise ValueError(
            f"{algo}: the environment's step did not return gymnasium's 5-tuple (obs, reward, terminated, "
            f"truncated, info) ({error}). A Safety-Gymnasium-style env returns the 6-tuple (obs, reward, cost, "
            "terminated, truncated, info): wrap it with sb3_cdcem.envs.wrappers.SafetyGymnasiumAdapter, which "
            "moves the cost into info['cost']."
        ) from error


def check_box_action_space(action_space: spaces.Space, algo: str) -> None:
    """Raise a clear error unless the action space is a bounded continuous ``Box``.

    :param action_space: the environment's action space
    :param algo: the algorithm's name, used in the message
    """
    if isinstance(action_space, (spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)):
        raise ValueError(
            f"{algo} plans over continuous actions and does not support the action space {action_space}. "
            "Use an environment with a gymnasium.spaces.Box action space (for discrete actions, use a "
            "model-free algorithm from stable-baselines3)."
        )
    if not isinstance(action_space, spaces.Box):
        raise ValueError(f"{algo} needs a gymnasium.spaces.Box action space, got {action_space}.")
    if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
        raise ValueError(
            f"{algo} needs a bounded Box action space, got low={action_space.low}, high={action_space.high}. "
            "Rescale the actions into finite bounds, e.g. with gymnasium.wrappers.RescaleAction or ClipAction."
        )


def check_finite_observation(obs: np.ndarray, where: str) -> None:
    """Raise a ``ValueError`` when an observation holds NaN or inf.

    :param obs: observation array (any shape)
    :param where: description of where it came from, used in the message
    """
    if not np.all(np.isfinite(obs)):
        raise ValueError(
            f"Non-finite observation (NaN or inf) from {where}. Check the environment, or wrap it with "
            "stable_baselines3.common.vec_env.VecCheckNan to find the step that produces it."
        )
