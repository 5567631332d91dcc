"""Train or tune this package's algorithms with rl-zoo3: ``python -m sb3_cdcem.train --algo mpc_cdcem --env ...``.

Every flag of ``python -m rl_zoo3.train`` works (``--conf-file``, ``-n``, ``--seed``, ``-tb``, ``-f``,
``--eval-freq``, ``--save-freq``, ``--save-replay-buffer``, ``--env-kwargs``, ``-params``, ``--vec-env``,
``-optimize``, ``--storage``, ``--study-name``, ...), plus:

``--cost-limit C``
    budget on the mean evaluation episodic cost used by the tuning objective and to pick ``best_model``
    (default: the config's ``cost_limit`` when it has one, else 25). See ``docs/tuning.md``.

Without ``--conf-file`` the package's own YAML for the algorithm (``rl_zoo_configs/<algo>.yml``) is used.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time

from sb3_cdcem.zoo import ZOO_ALGOS, require_zoo

_EXTRA_HELP = (
    "sb3-cdcem additions: --cost-limit C (budget on the mean evaluation episodic cost for -optimize and "
    "best_model; default: the config's cost_limit, else 25). Algorithms of this package: "
    + ", ".join(sorted(ZOO_ALGOS))
    + ". Without --conf-file, the package's rl_zoo_configs/<algo>.yml is used."
)


def split_cost_limit(argv: list[str]) -> tuple[float | None, list[str]]:
    """Take ``--cost-limit`` out of the command line (rl-zoo3's parser does not know it).

    :param argv: command-line arguments without the program name
    :return: the cost limit (None when absent) and the remaining arguments
    """
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--cost-limit", type=float, default=None)
    known, rest = parser.parse_known_args(argv)
    if known.cost_limit is not None and not known.cost_limit >= 0:
        raise SystemExit(f"--cost-limit must be >= 0, got {known.cost_limit}.")
    return known.cost_limit, rest


def prepare_study(argv: list[str], retries: int = 20) -> None:
    """Create the optuna study of an RDB ``--storage`` before rl-zoo3 does, retrying on races.

    Several workers started together on one database (SQLite file, PostgreSQL, MySQL) may collide while
    creating the tables or the study; each retries with a short wait until the study exists.

    :param argv: command-line arguments without the program name
    :param retries: attempts before giving up
    """
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("-optimize", "--optimize-hyperparameters", action="store_true")
    parser.add_argument("--storage", type=str, default=None)
    parser.add_argument("--study-name", type=str, default=None)
    known, _ = parser.parse_known_args(argv)
    if not known.optimize_hyperparameters or known.storage is None or "://" not in known.storage:
        return
    if known.study_name is None:
        return  # rl-zoo3 warns; every worker would get its own generated study
    import optuna

    for attempt in range(retries):
        try:
            optuna.create_study(storage=known.storage, study_name=known.study_name, load_if_exists=True,
                                direction="maximize")
            return
        except Exception:  # noqa: BLE001 - table/study creation races surface as various DB errors
            if attempt == retries - 1:
                raise
            time.sleep(0.5 + 0.25 * attempt)


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m sb3_cdcem.train``.

    :param argv: command-line arguments without the program name (default: ``sys.argv[1:]``)
    """
    require_zoo()
    from sb3_cdcem.zoo import register_with_zoo, safe_experiment_manager

    args = list(sys.argv[1:] if argv is None else argv)
    if "-h" in args or "--help" in args:
        print(_EXTRA_HELP + "\n")
    cost_limit, rest = split_cost_limit(args)
    register_with_zoo()
    prepare_study(rest)
    import rl_zoo3.train as zoo_train

    zoo_train.ExperimentManager = functools.partial(  # type: ignore[misc, assignment]
        safe_experiment_manager(), cost_limit=cost_limit)
    sys.argv = [sys.argv[0], *rest]
    zoo_train.train()


if __name__ == "__main__":
    main()
