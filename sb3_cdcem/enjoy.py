"""Evaluate a model trained by ``python -m sb3_cdcem.train``: mean return and mean episodic cost.

``python -m sb3_cdcem.enjoy --algo mpc_cdcem --env SafePointGoal1-v0 -f logs/ [--exp-id N] [-n EPISODES]
[--render] [--video-folder DIR [--video-length STEPS]] [--gym-packages MODULE ...] [--no-progress]``

The run folder follows rl-zoo3's layout (``<folder>/<algo>/<env>_<exp-id>/``); the env is rebuilt with the
``env_kwargs`` (and normalisation statistics) saved with the run. Prints one line per episode and a summary, with
a progress bar of the steps (an MPC agent plans at every step: ``-n`` defaults to 1 episode for the MPC
algorithms, 5 for the others). ``--render`` shows the env (``render_mode="human"``); ``--video-folder`` records the
first ``--video-length`` steps to an mp4 (``render_mode="rgb_array"``; Point-Goal's top-down renderer needs no
OpenGL).
User errors print one line ``... error: ...`` to stderr and exit with status 2 (an unknown ``--algo`` or
``--env``, a bad flag) or 1 (no trained model, another ``ValueError``).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from sb3_cdcem.train import OneLineArgumentParser, UsageError, cli_errors
from sb3_cdcem.zoo import ZOO_ALGOS, require_zoo

PROG = "python -m sb3_cdcem.enjoy"


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser of ``python -m sb3_cdcem.enjoy`` (needs rl-zoo3 for ``--env-kwargs``)."""
    from rl_zoo3.utils import StoreDict

    parser = OneLineArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--algo", required=True, help="algorithm name, e.g. " + ", ".join(sorted(ZOO_ALGOS)))
    parser.add_argument("--env", required=True, help="environment id")
    parser.add_argument("-f", "--folder", default="logs", help="log folder given to the training command")
    parser.add_argument("--exp-id", type=int, default=0, help="experiment id (0: the latest)")
    parser.add_argument("-n", "--n-episodes", type=int, default=None,
                        help="episodes to run (default: 1 for mpc_cdcem / mpc_cem, which plan every step; else 5)")
    parser.add_argument("--load-best", action="store_true", help="load best_model.zip (best evaluation)")
    parser.add_argument("--load-checkpoint", type=int, default=None, help="load rl_model_<N>_steps.zip")
    parser.add_argument("--load-last-checkpoint", action="store_true", help="load the last checkpoint")
    parser.add_argument("--stochastic", action="store_true", help="sample actions (default: deterministic)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the evaluation env")
    parser.add_argument("--device", default="auto", help="torch device")
    parser.add_argument("--cost-limit", type=float, default=None, help="print whether the mean cost is within it")
    parser.add_argument("--json", type=str, default=None, help="also write the results to this JSON file")
    parser.add_argument("--env-kwargs", type=str, nargs="+", default=None, action=StoreDict,
                        help="override env keyword arguments, rl-zoo3 syntax (key:value)")
    parser.add_argument("--render", action="store_true", help="show the env while it runs (render_mode='human')")
    parser.add_argument("--video-folder", default=None, help="record the first --video-length steps to an mp4 here")
    parser.add_argument("--video-length", type=int, default=200, help="steps of the video")
    parser.add_argument("--gym-packages", type=str, nargs="+", default=[],
                        help="extra modules to import first (they register their env ids), as in rl-zoo3")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Entry point of ``python -m sb3_cdcem.enjoy``.

    :param argv: command-line arguments without the program name (default: ``sys.argv[1:]``)
    :return: ``mean_reward``, ``std_reward``, ``mean_cost``, ``std_cost``, ``mean_length``
    """
    require_zoo()
    with cli_errors(PROG):
        return _enjoy(sys.argv[1:] if argv is None else argv)


def _enjoy(argv: list[str]) -> dict[str, float]:
    import importlib

    import gymnasium
    from rl_zoo3.utils import ALGOS

    from sb3_cdcem.common.evaluation import evaluate_with_cost
    from sb3_cdcem.record_video import record_video
    from sb3_cdcem.zoo import register_with_zoo
    from sb3_cdcem.zoo.runs import find_run, load_run_model, make_run_env

    register_with_zoo()
    args = build_parser().parse_args(argv)
    for package in args.gym_packages:
        try:
            importlib.import_module(package)
        except ImportError as error:
            raise UsageError(f"--gym-packages: cannot import {package!r} ({error}).") from None
    if args.algo not in ALGOS:
        raise UsageError(f"unknown --algo {args.algo!r}; use one of {sorted(ALGOS)}.")
    if args.n_episodes is None:
        args.n_episodes = 1 if args.algo.startswith("mpc") else 5
    if args.n_episodes < 1:
        raise UsageError(f"-n/--n-episodes must be >= 1, got {args.n_episodes}.")
    if args.video_length < 1:
        raise UsageError(f"--video-length must be >= 1, got {args.video_length}.")
    if args.render and args.video_folder is not None:
        raise UsageError("--render and --video-folder need different render modes: pass one of them.")
    if args.env not in gymnasium.registry:
        raise UsageError(f"unknown --env {args.env!r}: no such gymnasium id (this package's ids are listed in "
                         "docs/envs.md; pass --gym-packages for ids registered by another package).")
    try:
        run = find_run(args.algo, args.env, args.folder, args.exp_id, args.load_best, args.load_checkpoint,
                       args.load_last_checkpoint, args.env_kwargs)
    except FileNotFoundError as error:
        raise ValueError(str(error)) from None
    if args.render:
        modes = _render_modes(args.env)
        if "human" not in modes:
            raise UsageError(f"--render needs an env with render_mode 'human'; {args.env} offers {modes}: record a "
                             "video with --video-folder instead.")
    env = make_run_env(run, seed=args.seed, render_mode="human" if args.render else None)
    print(f"Loading {run.model_path}")
    model = load_run_model(run, env, args.device)
    if args.video_folder is not None:
        video_env = make_run_env(run, seed=args.seed, render_mode="rgb_array")
        video = record_video(model, video_env, args.video_folder, args.video_length,
                             name_prefix=f"{args.algo}-{args.env.replace('/', '-')}",
                             deterministic=not args.stochastic, progress_bar=not args.no_progress)
        print(f"Saved {video['path']}")
        model.set_env(env)
    rewards, costs, lengths = evaluate_with_cost(model, env, args.n_episodes, deterministic=not args.stochastic,
                                                 progress_bar=not args.no_progress, render=args.render)
    env.close()
    for k, (r, c, n) in enumerate(zip(rewards, costs, lengths)):
        print(f"episode {k}: return {r:.3f}  cost {c:.3f}  length {n}")
    result = {
        "mean_reward": float(rewards.mean()), "std_reward": float(rewards.std()),
        "mean_cost": float(costs.mean()), "std_cost": float(costs.std()), "mean_length": float(np.mean(lengths)),
    }
    line = (f"{args.algo} on {args.env}, {args.n_episodes} episodes: "
            f"mean return {result['mean_reward']:.3f} +/- {result['std_reward']:.3f}, "
            f"mean episodic cost {result['mean_cost']:.3f} +/- {result['std_cost']:.3f}")
    if args.cost_limit is not None:
        line += f" ({'within' if result['mean_cost'] <= args.cost_limit else 'ABOVE'} the limit {args.cost_limit})"
    print(line)
    if args.json is not None:
        with open(args.json, "w") as handle:
            json.dump(result, handle, indent=2)
    return result


def _render_modes(env_id: str) -> list[str]:
    """The render modes an env id declares (its class's ``metadata``)."""
    import gymnasium

    env = gymnasium.make(env_id)
    try:
        return list(env.metadata.get("render_modes", []))
    finally:
        env.close()


if __name__ == "__main__":
    main()
