"""Runs of ``python -m sb3_cdcem.train`` on disk: find one, rebuild its env, load its model.

The layout is rl-zoo3's: ``<folder>/<algo>/<env>_<exp-id>/`` holds the model (``<env>.zip``, ``best_model.zip``,
``rl_model_<N>_steps.zip``) and ``<env>/`` its ``config.yml``, ``args.yml``, ``env_kwargs.yml`` and, with
normalisation, ``vecnormalize.pkl``. ``enjoy``, ``record_video`` and ``push_to_hub`` use these helpers.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_cdcem.zoo.utils import ZOO_ALGOS, register_with_zoo, require_zoo


@dataclass
class Run:
    """A trained run found on disk.

    :param algo: rl-zoo3 algorithm name (``"mpc_cdcem"``, ...)
    :param env_id: gymnasium id of the env
    :param model_path: the model file
    :param log_path: the run folder (``<folder>/<algo>/<env>_<exp-id>``)
    :param config_dir: the folder of ``config.yml`` / ``args.yml`` / ``env_kwargs.yml``
    :param hyperparams: the saved hyperparameters (test mode)
    :param stats_path: the folder with ``vecnormalize.pkl``, or None
    :param env_kwargs: the env keyword arguments saved with the run (overrides applied)
    """

    algo: str
    env_id: str
    model_path: str
    log_path: str
    config_dir: str
    hyperparams: dict[str, Any] = field(default_factory=dict)
    stats_path: str | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)


def find_run(
    algo: str,
    env_id: str,
    folder: str = "logs",
    exp_id: int = 0,
    load_best: bool = False,
    load_checkpoint: int | None = None,
    load_last_checkpoint: bool = False,
    env_kwargs: dict[str, Any] | None = None,
) -> Run:
    """Find a run saved by the training command.

    :param algo: one of :data:`sb3_cdcem.zoo.ZOO_ALGOS` (or any rl-zoo3 algorithm)
    :param env_id: the env id the run trained on
    :param folder: the log folder given to the training command
    :param exp_id: the experiment id (0: the latest)
    :param load_best: take ``best_model.zip``
    :param load_checkpoint: take ``rl_model_<N>_steps.zip``
    :param load_last_checkpoint: take the last checkpoint
    :param env_kwargs: env keyword arguments that override the saved ones
    :return: the run
    :raises FileNotFoundError: when no such run exists (the message says how to train one)
    """
    require_zoo()
    from huggingface_sb3 import EnvironmentName
    from rl_zoo3.utils import get_model_path, get_saved_hyperparams

    register_with_zoo()
    env_name = EnvironmentName(env_id)
    try:
        _, model_path, log_path = get_model_path(
            exp_id, folder, algo, env_name, load_best,
            None if load_checkpoint is None else str(load_checkpoint), load_last_checkpoint,
        )
    except (AssertionError, ValueError) as error:
        raise FileNotFoundError(
            f"No trained model found: no {algo} model for {env_id} in {folder!r} ({str(error).rstrip('.')}). "
            f"Train one with "
            f"python -m sb3_cdcem.train --algo {algo} --env {env_id} -f {folder}."
        ) from None
    config_dir = os.path.join(log_path, env_name)
    hyperparams, stats_path = get_saved_hyperparams(config_dir, test_mode=True)
    kwargs = dict(hyperparams.pop("env_kwargs", None) or {})
    kwargs.update(env_kwargs or {})
    return Run(algo, env_id, model_path, log_path, config_dir, hyperparams, stats_path, kwargs)


def make_run_env(run: Run, seed: int = 0, render_mode: str | None = None) -> VecEnv:
    """The run's env for evaluation (its saved ``env_kwargs`` and normalisation statistics, one env).

    :param run: the run
    :param seed: seed of the env
    :param render_mode: ``"rgb_array"`` to record frames, ``"human"`` to show them, or None
    :return: the VecEnv
    """
    from rl_zoo3.utils import create_test_env

    kwargs = dict(run.env_kwargs)
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    return create_test_env(run.env_id, n_envs=1, stats_path=run.stats_path, seed=seed, should_render=False,
                           hyperparams=dict(run.hyperparams), env_kwargs=kwargs)


def load_run_model(run: Run, env: VecEnv | None, device: str = "auto") -> BaseAlgorithm:
    """Load the run's model.

    :param run: the run
    :param env: the env to attach (None: load without an env)
    :param device: torch device
    :return: the model
    """
    from rl_zoo3.utils import ALGOS

    if run.algo not in ALGOS:
        raise ValueError(f"Unknown algorithm {run.algo!r}; use one of {sorted(ZOO_ALGOS)} (or an rl-zoo3 name).")
    return ALGOS[run.algo].load(run.model_path, env=env, device=device)
