"""Train or tune this package's algorithms with rl-zoo3: ``python -m sb3_cdcem.train --algo mpc_cdcem --env ...``.

Every flag of ``python -m rl_zoo3.train`` works (``--conf-file``, ``-n``, ``--seed``, ``-tb``, ``-f``,
``--eval-freq``, ``--save-freq``, ``--save-replay-buffer``, ``--env-kwargs``, ``-params``, ``--vec-env``,
``-optimize``, ``--storage``, ``--study-name``, ...), plus:

``--cost-limit C``
    budget on the mean evaluation episodic cost used by the tuning objective and to pick ``best_model``
    (default: the config's ``cost_limit`` when it has one, else 25). See ``docs/tuning.md``.

With ``--track`` (Weights & Biases, ``pip install 'sb3-cdcem[track]'``) the run's config also gets ``cost_limit``,
the limit the evaluations used; the cost keys reach wandb through its TensorBoard sync. See ``docs/zoo.md``.

Without ``--conf-file`` the package's own YAML for the algorithm (``rl_zoo_configs/<algo>.yml``) is used.

User errors (an unknown ``--algo`` or ``--env``, a missing file, a ``ValueError`` from the settings) print one
line ``... error: ...`` to stderr and exit with status 2 (usage) or 1 (others); set ``SB3_CDCEM_TRACEBACK=1``
for the full traceback. A budget that cannot do what was asked (``-n`` not above the MPC agents'
``learning_starts``, or less than one rollout of an on-policy algorithm) prints one warning line.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import math
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, NoReturn

from sb3_cdcem.zoo import ZOO_ALGOS, require_zoo

_EXTRA_HELP = (
    "sb3-cdcem additions: --cost-limit C (budget on the mean evaluation episodic cost for -optimize and "
    "best_model; default: the config's cost_limit, else 25). Algorithms of this package: "
    + ", ".join(sorted(ZOO_ALGOS))
    + ". Without --conf-file, the package's rl_zoo_configs/<algo>.yml is used."
)

TRACEBACK_ENV_VAR = "SB3_CDCEM_TRACEBACK"
"""Set this environment variable to ``1`` to get the traceback instead of the one-line error of the commands."""


class UsageError(ValueError):
    """A wrong command line (unknown algorithm or env id, bad flag value): the commands exit with status 2."""


def one_line(message: object) -> str:
    """A message on one line (newlines and runs of spaces become single spaces).

    :param message: the message (an exception or a string)
    :return: the one-line text
    """
    return " ".join(str(message).split())


def fail(prog: str, message: object, status: int) -> NoReturn:
    """Print ``<prog>: error: <message>`` on one line to stderr and exit.

    :param prog: the command's name, e.g. ``"python -m sb3_cdcem.train"``
    :param message: what went wrong and how to fix it
    :param status: exit status (2: usage error, 1: other errors)
    :raises SystemExit: always, with ``status``
    """
    print(f"{prog}: error: {one_line(message)}", file=sys.stderr)
    raise SystemExit(status)


def warn(prog: str, message: object) -> None:
    """Print ``<prog>: warning: <message>`` on one line to stderr.

    :param prog: the command's name
    :param message: the warning
    """
    print(f"{prog}: warning: {one_line(message)}", file=sys.stderr, flush=True)


@contextmanager
def cli_errors(prog: str) -> Iterator[None]:
    """Turn user errors raised inside the block into one line on stderr and an exit status.

    :class:`UsageError` exits with 2; other ``ValueError`` and ``OSError`` (a missing file) exit with 1. With the
    environment variable :data:`TRACEBACK_ENV_VAR` set to ``1`` the exception propagates instead.

    :param prog: the command's name (prefix of the message)
    :raises SystemExit: on a user error
    """
    try:
        yield
    except (ValueError, OSError) as error:
        if os.environ.get(TRACEBACK_ENV_VAR, "") not in ("", "0"):
            raise
        if isinstance(error, FileNotFoundError) and error.filename is not None:
            message: object = f"{error.strerror}: {error.filename}"
        else:
            message = error
        fail(prog, message, 2 if isinstance(error, UsageError) else 1)


class OneLineArgumentParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (no usage block): ``<prog>: error: ... (see --help)``."""

    def error(self, message: str) -> NoReturn:
        """Print the error on one line and exit with status 2.

        :param message: argparse's message
        :raises SystemExit: always, with status 2
        """
        fail(self.prog, f"{message} (see {self.prog} --help)", 2)


PROG = "python -m sb3_cdcem.train"


def split_cost_limit(argv: list[str]) -> tuple[float | None, list[str]]:
    """Take ``--cost-limit`` out of the command line (rl-zoo3's parser does not know it).

    :param argv: command-line arguments without the program name
    :return: the cost limit (None when absent) and the remaining arguments
    """
    parser = OneLineArgumentParser(prog=PROG, add_help=False, allow_abbrev=False)
    parser.add_argument("--cost-limit", type=float, default=None)
    known, rest = parser.parse_known_args(argv)
    if known.cost_limit is not None and not known.cost_limit >= 0:
        raise UsageError(f"--cost-limit must be >= 0, got {known.cost_limit}.")
    return known.cost_limit, rest


def prepare_study(argv: list[str], retries: int = 20) -> None:
    """Create the optuna study of an RDB ``--storage`` before rl-zoo3 does, retrying on races.

    Several workers started together on one database (SQLite file, PostgreSQL, MySQL) may collide while
    creating the tables or the study; each retries with a short wait until the study exists.

    :param argv: command-line arguments without the program name
    :param retries: attempts before giving up
    """
    parser = OneLineArgumentParser(prog=PROG, add_help=False, allow_abbrev=False)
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


def check_command_line(argv: list[str]) -> None:
    """Check the arguments whose mistakes rl-zoo3 reports with a traceback or a page of usage.

    Imports the ``--gym-packages`` (as rl-zoo3 does), then checks that ``--algo`` is a known algorithm, ``--env``
    a registered env id, that ``--conf-file`` and ``-i/--trained-agent`` files exist, and that ``--track`` finds
    wandb.

    :param argv: command-line arguments without the program name (``--cost-limit`` removed)
    :raises UsageError: for an unknown algorithm or env id, a bad ``--gym-packages`` module, or ``--track``
        without wandb installed
    :raises FileNotFoundError: for a missing config or trained-agent file
    """
    import gymnasium
    import rl_zoo3.utils as zoo_utils

    import sb3_cdcem.envs  # noqa: F401  (registers the ids)

    parser = OneLineArgumentParser(prog=PROG, add_help=False, allow_abbrev=False)
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--gym-packages", nargs="+", default=[])
    parser.add_argument("-conf", "--conf-file", default=None)
    parser.add_argument("-i", "--trained-agent", default="")
    parser.add_argument("--track", action="store_true")
    known, _ = parser.parse_known_args(argv)
    if known.track:
        try:
            import wandb  # noqa: F401
        except ImportError as error:
            raise UsageError(f"--track needs Weights & Biases ({error}): pip install 'sb3-cdcem[track]' (or pip "
                             "install wandb); WANDB_MODE=offline tracks without an account.") from error
    if known.algo not in zoo_utils.ALGOS:
        raise UsageError(f"unknown --algo {known.algo!r}; this package's algorithms: {sorted(ZOO_ALGOS)} "
                         f"(rl-zoo3 also has {sorted(set(zoo_utils.ALGOS) - set(ZOO_ALGOS))}).")
    for module in known.gym_packages:
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise UsageError(f"--gym-packages {module!r} cannot be imported: {error}.") from error
    if known.env not in gymnasium.registry:
        import difflib

        close = difflib.get_close_matches(known.env, list(gymnasium.registry), n=3)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise UsageError(f"unknown --env {known.env!r}: no such gymnasium id.{hint} This package's ids are listed "
                         "in docs/envs.md; for another package's envs add --gym-packages <module>.")
    if known.conf_file is not None and known.conf_file.endswith((".yml", ".yaml", ".py")) \
            and not os.path.isfile(known.conf_file):
        raise FileNotFoundError(2, "--conf-file not found", known.conf_file)
    if known.trained_agent and not (known.trained_agent.endswith(".zip") and os.path.isfile(known.trained_agent)):
        raise FileNotFoundError(2, "-i/--trained-agent must be an existing .zip file", known.trained_agent)


def budget_warnings(model: Any, n_timesteps: int) -> list[str]:
    """Warnings for a training budget that cannot do what was asked.

    - an agent with ``learning_starts`` (the MPC agents, SB3's off-policy ones) acts randomly for its first
      ``learning_starts`` steps: with ``n_timesteps <= learning_starts`` it never plans nor trains;
    - an on-policy algorithm collects whole rollouts of ``n_steps * n_envs`` steps: with fewer steps asked, one
      whole rollout still runs.

    :param model: the algorithm about to learn
    :param n_timesteps: the training budget (environment steps)
    :return: one message per problem (empty: the budget is fine)
    """
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    messages = []
    learning_starts = getattr(model, "learning_starts", None)
    if isinstance(learning_starts, int) and n_timesteps <= learning_starts:
        messages.append(
            f"the budget n_timesteps={n_timesteps} is not above learning_starts={learning_starts}: "
            f"{type(model).__name__} will only take random actions, never plan or update its models, and log no "
            f"training scalars; pass -n above {learning_starts} or lower it with -params learning_starts:N."
        )
    if isinstance(model, OnPolicyAlgorithm):
        rollout = int(model.n_steps) * int(model.n_envs)
        if n_timesteps < rollout:
            run = math.ceil(n_timesteps / rollout) * rollout if n_timesteps > 0 else 0
            messages.append(
                f"the budget n_timesteps={n_timesteps} is less than one rollout (n_steps * n_envs = "
                f"{model.n_steps} * {model.n_envs} = {rollout}): {run} steps will actually run (one rollout, one "
                f"update); pass -n {rollout} or more, or lower it with -params n_steps:N."
            )
    return messages


def record_tracked_cost_limit(cost_limit: float) -> bool:
    """Store the cost limit of the evaluations in the config of the active Weights & Biases run (``--track``).

    rl-zoo3 puts its own flags in the run's config, not ``--cost-limit`` (this command takes it out of the command
    line first), and the limit can come from the algorithm's YAML or the default: the config key ``cost_limit``
    records the one that ``eval/constrained_score`` and ``best_model`` used. Does nothing without an active run
    (and never imports wandb).

    :param cost_limit: the limit (``SafeExperimentManager.cost_limit``)
    :return: whether a run was updated
    """
    wandb = sys.modules.get("wandb")
    run = getattr(wandb, "run", None) if wandb is not None else None
    if run is None:
        return False
    run.config.update({"cost_limit": float(cost_limit)}, allow_val_change=True)
    return True


def _experiment_manager(cost_limit: float | None) -> Any:
    """``SafeExperimentManager`` that warns about budgets before learning (see :func:`budget_warnings`) and, with
    ``--track``, records the cost limit in the wandb run (see :func:`record_tracked_cost_limit`)."""
    from sb3_cdcem.zoo import safe_experiment_manager

    base = safe_experiment_manager()

    class BudgetCheckedExperimentManager(base):  # type: ignore[valid-type, misc]
        def learn(self, model: Any) -> None:
            for message in budget_warnings(model, int(self.n_timesteps)):
                warn(PROG, message)
            if getattr(self.args, "track", False):
                record_tracked_cost_limit(self.cost_limit)
            super().learn(model)

    return functools.partial(BudgetCheckedExperimentManager, cost_limit=cost_limit)


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m sb3_cdcem.train``.

    :param argv: command-line arguments without the program name (default: ``sys.argv[1:]``)
    :raises SystemExit: with status 2 for a usage error, 1 for another user error (one line on stderr)
    """
    require_zoo()
    from sb3_cdcem.zoo import register_with_zoo

    args = list(sys.argv[1:] if argv is None else argv)
    if "-h" in args or "--help" in args:
        print(_EXTRA_HELP + "\n")
    with cli_errors(PROG):
        cost_limit, rest = split_cost_limit(args)
        register_with_zoo()
        if "-h" not in args and "--help" not in args:
            check_command_line(rest)
        prepare_study(rest)
        import rl_zoo3.train as zoo_train

        zoo_train.ExperimentManager = _experiment_manager(cost_limit)  # type: ignore[misc, assignment]
        sys.argv = [sys.argv[0], *rest]
        zoo_train.train()


if __name__ == "__main__":
    main()
