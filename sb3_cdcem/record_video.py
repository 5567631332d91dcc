"""Record a video of a model trained by ``python -m sb3_cdcem.train`` (rl-zoo3's ``record_video``).

``python -m sb3_cdcem.record_video --algo mpc_cdcem --env SafeHazardPoint-v0 -f logs/ [-o videos/] [-n STEPS]``

Frames come from the env's ``render_mode="rgb_array"`` (Point-Goal's top-down renderer needs no OpenGL) and
are written by SB3's ``VecVideoRecorder`` (moviepy). The MPC agents plan at every step, so the default length
is short; a progress bar shows the steps.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecVideoRecorder
from tqdm import tqdm

from sb3_cdcem.common.cost_signal import costs_from_infos
from sb3_cdcem.common.validation import check_int


def record_video(
    model: BaseAlgorithm,
    env: VecEnv,
    video_folder: str,
    video_length: int = 200,
    name_prefix: str = "replay",
    deterministic: bool = True,
    progress_bar: bool = True,
) -> dict[str, Any]:
    """Run ``model`` on ``env`` for ``video_length`` steps and write the frames to an mp4 file.

    :param model: anything with SB3's ``predict``
    :param env: a one-env VecEnv whose env renders ``rgb_array`` frames
    :param video_folder: where the video goes
    :param video_length: steps to record
    :param name_prefix: file name prefix (SB3 appends ``-step-0-to-step-<N>.mp4``)
    :param deterministic: deterministic actions
    :param progress_bar: show a tqdm progress bar
    :return: ``path`` of the video, ``steps``, ``return`` and ``cost`` summed over the recorded steps
    """
    check_int("video_length", video_length, 1)
    if env.render_mode != "rgb_array":
        raise ValueError(
            f"record_video needs an env made with render_mode='rgb_array', got render_mode={env.render_mode!r}."
        )
    os.makedirs(video_folder, exist_ok=True)
    recorder = VecVideoRecorder(env, video_folder, record_video_trigger=lambda step: step == 0,
                                video_length=video_length, name_prefix=name_prefix)
    obs = recorder.reset()
    state = None
    episode_start = np.ones((env.num_envs,), dtype=bool)
    total_reward, total_cost = 0.0, 0.0
    try:
        for _ in tqdm(range(video_length), desc="recording", unit="step", disable=not progress_bar):
            action, state = model.predict(obs, state=state, episode_start=episode_start,  # type: ignore[arg-type]
                                          deterministic=deterministic)
            obs, rewards, dones, infos = recorder.step(action)
            total_reward += float(np.sum(rewards))
            total_cost += float(costs_from_infos(infos).sum())
            episode_start = dones
    finally:
        recorder.close()
    path = os.path.join(video_folder, f"{name_prefix}-step-0-to-step-{video_length}.mp4")
    if not os.path.isfile(path):
        raise RuntimeError(f"The video recorder wrote no file at {path} (is moviepy installed?).")
    return {"path": path, "steps": video_length, "return": total_reward, "cost": total_cost}


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser of ``python -m sb3_cdcem.record_video``."""
    parser = argparse.ArgumentParser(prog="python -m sb3_cdcem.record_video", description=__doc__.splitlines()[0])
    parser.add_argument("--algo", required=True, help="algorithm name (mpc_cdcem, mpc_cem, cpo, ppo_lagrangian)")
    parser.add_argument("--env", required=True, help="environment id")
    parser.add_argument("-f", "--folder", default="logs", help="log folder given to the training command")
    parser.add_argument("-o", "--output-folder", default=None, help="video folder (default: <run>/videos)")
    parser.add_argument("-n", "--n-timesteps", type=int, default=200, help="steps to record")
    parser.add_argument("--exp-id", type=int, default=0, help="experiment id (0: the latest)")
    parser.add_argument("--load-best", action="store_true", help="load best_model.zip")
    parser.add_argument("--stochastic", action="store_true", help="sample actions (default: deterministic)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the env")
    parser.add_argument("--device", default="auto", help="torch device")
    parser.add_argument("--gym-packages", type=str, nargs="+", default=[],
                        help="extra modules to import (they register their env ids)")
    return parser


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Entry point of ``python -m sb3_cdcem.record_video``.

    :param argv: command-line arguments without the program name (default: ``sys.argv[1:]``)
    :return: what :func:`record_video` returns
    """
    import importlib

    from sb3_cdcem.zoo.runs import find_run, load_run_model, make_run_env

    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    for package in args.gym_packages:
        importlib.import_module(package)
    run = find_run(args.algo, args.env, args.folder, args.exp_id, args.load_best)
    env = make_run_env(run, seed=args.seed, render_mode="rgb_array")
    model = load_run_model(run, env, args.device)
    folder = args.output_folder or os.path.join(run.log_path, "videos")
    prefix = f"{args.algo}-{run.env_id.replace('/', '-')}"
    result = record_video(model, env, folder, args.n_timesteps, name_prefix=prefix, deterministic=not args.stochastic)
    print(f"Saved {result['path']} ({result['steps']} steps, return {result['return']:.3f}, cost {result['cost']:.3f})")
    return result


if __name__ == "__main__":
    main()
