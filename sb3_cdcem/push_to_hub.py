"""Share a model trained by ``python -m sb3_cdcem.train`` on the Hugging Face Hub (rl-zoo3's ``push_to_hub``).

``python -m sb3_cdcem.push_to_hub --algo mpc_cdcem --env SafeHazardPoint-v0 -f logs/ -orga ORG
[--repo-name NAME] [-n EPISODES] [--video-length N | --no-video] [--cost-limit C] [--dry-run DIR]``

The repository folder holds the model (``<algo>-<env>.zip``), the run's ``config.yml``, ``args.yml`` and
``env_kwargs.yml`` (and ``vec_normalize.pkl``), ``results.json`` (mean return and mean episodic cost), a video
``replay.mp4`` and a model card ``README.md`` that reports the mean cost beside the mean return, with the cost
limit and the env. The layout is rl-zoo3's, so ``python -m sb3_cdcem.load_from_hub`` (and rl-zoo3's) can put it
back into a log folder. ``--dry-run DIR`` writes the folder and uploads nothing (needs no network or token).
Needs the ``hub`` extra: ``pip install 'sb3-cdcem[hub]'``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from typing import Any

import numpy as np

from sb3_cdcem.common.validation import check_float, check_int

#: Files of a run's config folder copied into the repository (those that exist).
CONFIG_FILES = ("config.yml", "args.yml", "env_kwargs.yml")


def model_card(algo: str, env_id: str, results: dict[str, Any], config_text: str, repo_id: str) -> str:
    """The model card (``README.md``) of a shared model: Hub metadata, return and cost, usage, hyperparameters.

    :param algo: rl-zoo3 algorithm name
    :param env_id: the env id
    :param results: ``mean_reward``, ``std_reward``, ``mean_cost``, ``std_cost``, ``n_episodes``, ``cost_limit``
    :param config_text: the run's ``config.yml``
    :param repo_id: ``<organisation>/<repository>``
    :return: the card's Markdown text
    """
    import yaml

    from sb3_cdcem.zoo.utils import ZOO_ALGOS

    class_name = ZOO_ALGOS.get(algo, algo)
    reward = f"{results['mean_reward']:.2f} +/- {results['std_reward']:.2f}"
    cost = f"{results['mean_cost']:.2f} +/- {results['std_cost']:.2f}"
    metrics = [
        {"type": "mean_reward", "value": reward, "name": "mean_reward", "verified": False},
        {"type": "mean_cost", "value": cost, "name": "mean_cost", "verified": False},
    ]
    metadata = {
        "library_name": "stable-baselines3",
        "tags": [env_id, "deep-reinforcement-learning", "reinforcement-learning", "safe-reinforcement-learning",
                 "stable-baselines3", "sb3-cdcem"],
        "model-index": [{
            "name": class_name,
            "results": [{
                "task": {"type": "reinforcement-learning", "name": "reinforcement-learning"},
                "dataset": {"name": env_id, "type": env_id},
                "metrics": metrics,
            }],
        }],
    }
    limit = results.get("cost_limit")
    if limit is None:
        within = "no cost limit given"
    else:
        within = f"{'within' if results['mean_cost'] <= limit else 'above'} the cost limit {limit:g}"
    return (
        "---\n" + yaml.safe_dump(metadata, sort_keys=False) + "---\n\n"
        f"# {class_name} agent on {env_id}\n\n"
        f"A **{class_name}** agent of sb3-cdcem (safe reinforcement learning for "
        f"Stable-Baselines3) trained on **{env_id}**. Every step of the env reports a constraint cost in "
        "`info[\"cost\"]`; the agent is judged on its return and on its episodic cost.\n\n"
        f"| mean return | mean episodic cost | cost limit | evaluation episodes |\n|---:|---:|---:|---:|\n"
        f"| {reward} | {cost} | {'-' if limit is None else f'{limit:g}'} | {results['n_episodes']} |\n\n"
        f"Mean episodic cost: {within}.\n\n"
        "## Usage\n\n"
        "```bash\n"
        "pip install 'sb3-cdcem[zoo,hub]'\n"
        f"python -m sb3_cdcem.load_from_hub --algo {algo} --env {env_id} -orga {repo_id.split('/')[0]} "
        f"--repo-name {repo_id.split('/')[-1]} -f logs/\n"
        f"python -m sb3_cdcem.enjoy --algo {algo} --env {env_id} -f logs/\n"
        "```\n\n"
        "## Hyperparameters\n\n```yaml\n" + config_text.rstrip() + "\n```\n"
    )


def package_run(
    algo: str,
    env_id: str,
    folder: str,
    repo_dir: str,
    repo_id: str,
    exp_id: int = 0,
    n_eval_episodes: int = 5,
    video_length: int = 200,
    cost_limit: float | None = None,
    seed: int = 0,
    device: str = "auto",
) -> dict[str, Any]:
    """Write the repository folder of a run: model, config, results, video and model card.

    :param algo: rl-zoo3 algorithm name
    :param env_id: the env id
    :param folder: the log folder of the training command
    :param repo_dir: the folder to write (created)
    :param repo_id: ``<organisation>/<repository>`` (for the card)
    :param exp_id: experiment id (0: the latest)
    :param n_eval_episodes: evaluation episodes for the reported return and cost
    :param video_length: steps of the video (0: no video)
    :param cost_limit: the cost limit to report (None: the config's ``cost_limit`` if it has one)
    :param seed: seed of the evaluation env
    :param device: torch device
    :return: the results written to ``results.json``
    """
    from huggingface_sb3 import EnvironmentName, ModelName

    from sb3_cdcem.common.evaluation import evaluate_with_cost
    from sb3_cdcem.record_video import record_video
    from sb3_cdcem.zoo.runs import find_run, load_run_model, make_run_env

    check_int("n_eval_episodes", n_eval_episodes, 1)
    check_int("video_length", video_length, 0)
    run = find_run(algo, env_id, folder, exp_id)
    os.makedirs(repo_dir, exist_ok=True)
    env_name = EnvironmentName(env_id)
    shutil.copy(run.model_path, os.path.join(repo_dir, ModelName(algo, env_name).filename))
    for name in CONFIG_FILES:
        src = os.path.join(run.config_dir, name)
        if os.path.isfile(src):
            shutil.copy(src, os.path.join(repo_dir, name))
    if not os.path.isfile(os.path.join(repo_dir, "env_kwargs.yml")):  # rl-zoo3's load_from_hub asks for it
        import yaml

        with open(os.path.join(repo_dir, "env_kwargs.yml"), "w") as handle:
            yaml.safe_dump(run.env_kwargs, handle)
    if run.stats_path is not None and os.path.isfile(os.path.join(run.stats_path, "vecnormalize.pkl")):
        shutil.copy(os.path.join(run.stats_path, "vecnormalize.pkl"), os.path.join(repo_dir, "vec_normalize.pkl"))

    env = make_run_env(run, seed=seed)
    model = load_run_model(run, env, device)
    rewards, costs, lengths = evaluate_with_cost(model, env, n_eval_episodes)
    env.close()
    if cost_limit is None:
        config_limit = run.hyperparams.get("cost_limit")
        cost_limit = None if config_limit is None else float(config_limit)
    results: dict[str, Any] = {
        "algo": algo, "env_id": env_id, "n_episodes": n_eval_episodes,
        "mean_reward": float(rewards.mean()), "std_reward": float(rewards.std()),
        "mean_cost": float(costs.mean()), "std_cost": float(costs.std()), "mean_length": float(np.mean(lengths)),
        "cost_limit": cost_limit,
    }
    with open(os.path.join(repo_dir, "results.json"), "w") as handle:
        json.dump(results, handle, indent=2)

    if video_length > 0:
        video_env = make_run_env(run, seed=seed, render_mode="rgb_array")
        model.set_env(video_env)
        with tempfile.TemporaryDirectory() as tmp:
            video = record_video(model, video_env, tmp, video_length)
            shutil.move(video["path"], os.path.join(repo_dir, "replay.mp4"))

    config_path = os.path.join(run.config_dir, "config.yml")
    config_text = open(config_path).read() if os.path.isfile(config_path) else ""
    with open(os.path.join(repo_dir, "README.md"), "w") as handle:
        handle.write(model_card(algo, env_id, results, config_text, repo_id))
    return results


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser of ``python -m sb3_cdcem.push_to_hub``."""
    parser = argparse.ArgumentParser(prog="python -m sb3_cdcem.push_to_hub", description=__doc__.splitlines()[0])
    parser.add_argument("--algo", required=True, help="algorithm name (mpc_cdcem, mpc_cem, cpo, ppo_lagrangian)")
    parser.add_argument("--env", required=True, help="environment id")
    parser.add_argument("-f", "--folder", default="logs", help="log folder given to the training command")
    parser.add_argument("-orga", "--organization", required=True, help="Hugging Face user or organisation")
    parser.add_argument("--repo-name", default=None, help="repository name (default: <algo>-<env>)")
    parser.add_argument("--exp-id", type=int, default=0, help="experiment id (0: the latest)")
    parser.add_argument("-n", "--n-eval-episodes", type=int, default=5, help="evaluation episodes")
    parser.add_argument("--video-length", type=int, default=200, help="steps of the replay video")
    parser.add_argument("--no-video", action="store_true", help="do not record a video")
    parser.add_argument("--cost-limit", type=float, default=None, help="cost limit reported in the card")
    parser.add_argument("--seed", type=int, default=0, help="seed of the evaluation env")
    parser.add_argument("--device", default="auto", help="torch device")
    parser.add_argument("-m", "--commit-message", default="Upload an sb3-cdcem agent", help="commit message")
    parser.add_argument("--dry-run", default=None, metavar="DIR",
                        help="write the repository folder to DIR and upload nothing")
    return parser


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Entry point of ``python -m sb3_cdcem.push_to_hub``.

    :param argv: command-line arguments without the program name (default: ``sys.argv[1:]``)
    :return: the evaluation results, with ``repo_id`` and ``repo_dir``
    """
    from huggingface_sb3 import EnvironmentName, ModelName

    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    if args.cost_limit is not None:
        check_float("--cost-limit", args.cost_limit, 0.0)
    repo_name = args.repo_name or str(ModelName(args.algo, EnvironmentName(args.env)))
    repo_id = f"{args.organization}/{repo_name}"
    video_length = 0 if args.no_video else args.video_length
    if args.dry_run is not None:
        results = package_run(args.algo, args.env, args.folder, args.dry_run, repo_id, args.exp_id,
                              args.n_eval_episodes, video_length, args.cost_limit, args.seed, args.device)
        files = ", ".join(sorted(os.listdir(args.dry_run)))
        print(f"Dry run: the repository {repo_id} is in {args.dry_run} ({files})")
        return {**results, "repo_id": repo_id, "repo_dir": args.dry_run}
    from huggingface_hub import HfApi

    with tempfile.TemporaryDirectory() as repo_dir:
        results = package_run(args.algo, args.env, args.folder, repo_dir, repo_id, args.exp_id,
                              args.n_eval_episodes, video_length, args.cost_limit, args.seed, args.device)
        api = HfApi()
        api.create_repo(repo_id, exist_ok=True)
        api.upload_folder(repo_id=repo_id, folder_path=repo_dir, commit_message=args.commit_message)
    print(f"Pushed to https://huggingface.co/{repo_id}")
    return {**results, "repo_id": repo_id, "repo_dir": None}


if __name__ == "__main__":
    main()
