"""``make_cost_vec_env``: SB3's ``make_vec_env`` whose monitor files get the episodic cost."""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from typing import Any

import gymnasium as gym
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_cdcem.common.monitor import EpisodeCostInfo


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
    """``make_vec_env`` with the same arguments as stable-baselines3's, building
    ``Monitor(EpisodeCostInfo(wrapper_class(env)))``.

    Monitor files (``<monitor_dir>/<rank>.monitor.csv``) get an ``episode_cost`` column. Unlike SB3's
    ``make_vec_env``, ``wrapper_class`` (rl-zoo3's ``env_wrapper``) goes *inside* the monitor: a wrapper that adds
    or changes ``info["cost"]`` (``CostFunctionWrapper``, an action repeat) changes what the algorithm sees, so the
    monitor must record the same cost, return and length. One path for the cost: env, wrappers, then the
    algorithm, the monitor file, TensorBoard and the evaluation all read the same ``info["cost"]``. Each env's
    thunk imports :mod:`sb3_cdcem.envs` first, so env ids of this package resolve in subprocess workers.

    :param env_id: a registered id or a callable returning an env
    :param n_envs: number of envs
    :param seed: base seed (env ``rank`` gets ``seed + rank`` for its action space, the VecEnv is seeded with it)
    :param start_index: rank of the first env
    :param monitor_dir: folder of the monitor CSVs (None: no file)
    :param wrapper_class: wrapper applied to the env, inside the monitor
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
            if wrapper_class is not None:
                env = wrapper_class(env, **wrapper_kwargs)
            return Monitor(EpisodeCostInfo(env), filename=path, info_keywords=keywords, **monitor_kwargs)

        return _init

    cls: Any = vec_env_cls or DummyVecEnv
    vec_env = cls([thunk(start_index + i) for i in range(n_envs)], **(vec_env_kwargs or {}))
    vec_env.seed(seed)
    return vec_env
