"""Evaluate a model trained by ``python -m sb3_cdcem.train``: mean return and mean episodic cost.

``python -m sb3_cdcem.enjoy --algo mpc_cdcem --env SafePointGoal1-v0 -f logs/ [--exp-id N] [-n EPISODES]``

The run folder follows rl-zoo3's layout (``<folder>/<algo>/<env>_<exp-id>/``); the env is rebuilt with the
``env_kwargs`` (and normalisation statistics) saved with the run. Prints one line per episode and a summary.
User errors print one line ``... error: ...`` to stderr and exit with status 2 (an unknown ``--algo`` or
``--env``, a bad flag) or 1 (no trained model, another ``ValueError``).
"""

from __future__ import annotations

import argparse
import json
import os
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
    parser.add_argument("-n", "--n-episodes", type=int, default=5, help="episodes to run")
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
    import gymnasium
    from huggingface_sb3 import EnvironmentName
    from rl_zoo3.utils import ALGOS, create_test_env, get_model_path, get_saved_hyperparams

    import sb3_cdcem.envs  # noqa: F401  (registers the ids)
    from sb3_cdcem.common.evaluation import evaluate_with_cost
    from sb3_cdcem.zoo import register_with_zoo

    register_with_zoo()
    args = build_parser().parse_args(argv)
    if args.algo not in ALGOS:
        raise UsageError(f"unknown --algo {args.algo!r}; use one of {sorted(ALGOS)}.")
    if args.n_episodes < 1:
        raise UsageError(f"-n/--n-episodes must be >= 1, got {args.n_episodes}.")
    if args.env not in gymnasium.registry:
        raise UsageError(f"unknown --env {args.env!r}: no such gymnasium id (this package's ids are listed in "
                         "docs/envs.md).")
    env_name = EnvironmentName(args.env)
    try:
        _, model_path, log_path = get_model_path(args.exp_id, args.folder, args.algo, env_name, args.load_best,
                                                 None if args.load_checkpoint is None else str(args.load_checkpoint),
                                                 args.load_last_checkpoint)
    except (AssertionError, ValueError) as error:
        raise ValueError(f"No trained model found: {str(error).rstrip('.')}. Train one with python -m sb3_cdcem.train "
                         f"--algo {args.algo} --env {args.env} -f {args.folder}.") from error
    hyperparams, stats_path = get_saved_hyperparams(os.path.join(log_path, env_name), test_mode=True)
    env_kwargs = dict(hyperparams.pop("env_kwargs", None) or {})
    env_kwargs.update(args.env_kwargs or {})
    env = create_test_env(args.env, n_envs=1, stats_path=stats_path, seed=args.seed, should_render=False,
                          hyperparams=hyperparams, env_kwargs=env_kwargs)
    print(f"Loading {model_path}")
    model = ALGOS[args.algo].load(model_path, env=env, device=args.device)
    rewards, costs, lengths = evaluate_with_cost(model, env, args.n_episodes, deterministic=not args.stochastic)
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


if __name__ == "__main__":
    main()
