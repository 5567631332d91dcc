"""Put a shared model back into a log folder, from the Hugging Face Hub or a local copy of its repository.

``python -m sb3_cdcem.load_from_hub --algo mpc_cdcem --env SafeHazardPoint-v0 -orga ORG -f logs/
[--repo-name NAME] [--local-repo DIR] [--exp-id N] [--force]``

The run lands in rl-zoo3's layout (``<folder>/<algo>/<env>_<N>/``), so ``python -m sb3_cdcem.enjoy`` and
``record_video`` find it. ``--local-repo DIR`` reads a repository folder already on disk (a clone, or the
folder of ``push_to_hub --dry-run``) and needs no network. Needs the ``hub`` extra for downloads.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys

#: Files a repository must hold besides the model (``vec_normalize.pkl`` is copied when present).
REQUIRED_FILES = ("config.yml",)
OPTIONAL_FILES = ("args.yml", "env_kwargs.yml", "vec_normalize.pkl", "results.json", "replay.mp4", "README.md")


def fetch_repo(repo_id: str, local_repo: str | None = None) -> str:
    """The folder of a model repository: ``local_repo`` itself, or a snapshot downloaded from the Hub.

    :param repo_id: ``<organisation>/<repository>``
    :param local_repo: a repository folder on disk (None: download)
    :return: the folder
    """
    if local_repo is not None:
        if not os.path.isdir(local_repo):
            raise FileNotFoundError(f"--local-repo {local_repo!r} is not a folder.")
        return local_repo
    from huggingface_hub import snapshot_download

    return snapshot_download(repo_id=repo_id)


def install_run(repo_dir: str, algo: str, env_id: str, folder: str, exp_id: int = 0, force: bool = False) -> str:
    """Copy a model repository into ``<folder>/<algo>/<env>_<N>/`` (rl-zoo3's layout).

    :param repo_dir: the repository folder
    :param algo: rl-zoo3 algorithm name
    :param env_id: the env id
    :param folder: the log folder
    :param exp_id: the experiment id to create (0: one more than the latest)
    :param force: overwrite an existing run folder
    :return: the run folder
    """
    from huggingface_sb3 import EnvironmentName, ModelName

    env_name = EnvironmentName(env_id)
    model_file = os.path.join(repo_dir, ModelName(algo, env_name).filename)
    missing = [name for name in (os.path.basename(model_file), *REQUIRED_FILES)
               if not os.path.isfile(os.path.join(repo_dir, name))]
    if missing:
        raise FileNotFoundError(
            f"The repository folder {repo_dir!r} lacks {missing} (has {sorted(os.listdir(repo_dir))}); is it the "
            f"repository of a {algo} agent on {env_id} shared by python -m sb3_cdcem.push_to_hub?"
        )
    algo_dir = os.path.join(folder, algo)
    if exp_id == 0:
        from rl_zoo3.utils import get_latest_run_id

        exp_id = get_latest_run_id(algo_dir, env_name) + 1
    log_path = os.path.join(algo_dir, f"{env_name}_{exp_id}")
    if os.path.isdir(log_path):
        if not force:
            raise FileExistsError(f"{log_path} already exists: pass --force to overwrite it, or --exp-id 0.")
        shutil.rmtree(log_path)
    config_dir = os.path.join(log_path, env_name)
    os.makedirs(config_dir)
    shutil.copy(model_file, os.path.join(log_path, f"{env_name}.zip"))
    for name in (*REQUIRED_FILES, *OPTIONAL_FILES):
        src = os.path.join(repo_dir, name)
        if not os.path.isfile(src):
            continue
        if name == "vec_normalize.pkl":
            shutil.copy(src, os.path.join(config_dir, "vecnormalize.pkl"))
        elif name.endswith(".yml"):
            shutil.copy(src, os.path.join(config_dir, name))
        else:
            shutil.copy(src, os.path.join(log_path, name))
    return log_path


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser of ``python -m sb3_cdcem.load_from_hub``."""
    parser = argparse.ArgumentParser(prog="python -m sb3_cdcem.load_from_hub", description=__doc__.splitlines()[0])
    parser.add_argument("--algo", required=True, help="algorithm name (mpc_cdcem, mpc_cem, cpo, ppo_lagrangian)")
    parser.add_argument("--env", required=True, help="environment id")
    parser.add_argument("-orga", "--organization", default="local", help="Hugging Face user or organisation")
    parser.add_argument("--repo-name", default=None, help="repository name (default: <algo>-<env>)")
    parser.add_argument("-f", "--folder", default="logs", help="log folder to put the run in")
    parser.add_argument("--local-repo", default=None, help="a repository folder on disk instead of the Hub")
    parser.add_argument("--exp-id", type=int, default=0, help="experiment id to create (0: the next free one)")
    parser.add_argument("--force", action="store_true", help="overwrite an existing run folder")
    return parser


def main(argv: list[str] | None = None) -> str:
    """Entry point of ``python -m sb3_cdcem.load_from_hub``.

    :param argv: command-line arguments without the program name (default: ``sys.argv[1:]``)
    :return: the run folder
    """
    from huggingface_sb3 import EnvironmentName, ModelName

    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    repo_name = args.repo_name or str(ModelName(args.algo, EnvironmentName(args.env)))
    repo_dir = fetch_repo(f"{args.organization}/{repo_name}", args.local_repo)
    log_path = install_run(repo_dir, args.algo, args.env, args.folder, args.exp_id, args.force)
    print(f"Saved to {log_path}; run python -m sb3_cdcem.enjoy --algo {args.algo} --env {args.env} -f {args.folder}")
    return log_path


if __name__ == "__main__":
    main()
