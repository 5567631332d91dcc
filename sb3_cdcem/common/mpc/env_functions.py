"""What an environment may offer the MPC planner: known ``torch_reward`` / ``torch_cost`` and a ``model_structure``.

See :class:`sb3_cdcem.common.type_aliases.PlannerEnv` for the contract. The user's keywords come first,
then the (first, unwrapped) environment's attributes; what neither gives is learned from data.
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import VecEnv, VecNormalize, unwrap_vec_wrapper

from sb3_cdcem.common.type_aliases import TransitionFn


def env_function(env: gym.Env | VecEnv | None, name: str) -> Any:
    """Look up the attribute ``name`` on the (unwrapped) environment, for a VecEnv on its first env.

    Warns when a VecEnv normalises observations (``VecNormalize(norm_obs=True)``): the env's functions work on
    raw observations.

    :param env: a gymnasium env, a VecEnv or None
    :param name: ``"torch_reward"``, ``"torch_cost"`` or ``"model_structure"``
    :return: the attribute, or None when the env has none
    """
    if env is None:
        return None
    if isinstance(env, VecEnv):
        if not env.has_attr(name):
            return None
        fn = env.get_attr(name, indices=[0])[0]
        normalizer = unwrap_vec_wrapper(env, VecNormalize)
        if isinstance(normalizer, VecNormalize) and normalizer.norm_obs:
            warnings.warn(
                f"The environment's {name} works on raw observations, but the VecEnv normalises them "
                "(VecNormalize with norm_obs=True): pass a function of normalised observations explicitly, or "
                "use norm_obs=False.",
                stacklevel=3,
            )
        return fn
    return getattr(env.unwrapped, name, None)


def resolve_functions(
    reward_fn: TransitionFn | None,
    cost_fn: TransitionFn | None,
    env: gym.Env | VecEnv | None,
    use_env_functions: bool = True,
) -> tuple[TransitionFn | None, TransitionFn | None]:
    """The known reward and cost functions for planning: the user's first, then the env's ``torch_*`` methods.

    :param reward_fn: the user's reward function ``fn(obs, action, next_obs)``, or None
    :param cost_fn: the user's per-step cost function ``fn(obs, action, next_obs)``, or None
    :param env: the environment, or None
    :param use_env_functions: look at the environment's ``torch_reward`` / ``torch_cost``
    :return: the reward and cost functions, None for each that must be learned
    :raises ValueError: when a user's function or an env attribute is not callable
    """
    found: list[TransitionFn | None] = []
    for user_fn, attr in ((reward_fn, "torch_reward"), (cost_fn, "torch_cost")):
        if user_fn is not None and not callable(user_fn):
            raise ValueError(f"{attr[6:]}_fn must be a callable fn(obs, action, next_obs), got {user_fn!r}.")
        fn = user_fn if user_fn is not None else (env_function(env, attr) if use_env_functions else None)
        if fn is not None and not callable(fn):
            raise ValueError(f"env.unwrapped.{attr} must be callable fn(obs, action, next_obs), got {fn!r}.")
        found.append(fn)
    return found[0], found[1]
