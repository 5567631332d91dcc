"""Learning curves of return and episodic cost from TensorBoard runs or monitor CSVs.

``python -m sb3_cdcem.plot [LABEL=]DIR [[LABEL=]DIR ...] -o curves.png [--cost-limit 25] [--metric rollout|eval]``

Each ``DIR`` is searched recursively for runs: a folder holding ``events.out.tfevents.*`` files is one
TensorBoard run; a folder holding ``*.monitor.csv`` files (one per parallel env) is one monitor run. Runs
are grouped into curves by ``LABEL`` when given, else by name: a TensorBoard run folder ``PPOLagrangian_3``
is labelled ``PPOLagrangian``, a monitor run folder (rl-zoo3's ``logs/<algo>/<env>_<id>``) by its parent
``<algo>``. Every group is drawn as the mean over its runs (seeds) on a common step grid, with a band of
one standard deviation (``--spread std``) or min-max (``--spread minmax``).

TensorBoard keys: ``rollout/ep_rew_mean`` and ``rollout/ep_cost_mean`` (``--metric rollout``, the
algorithms' training statistics) or ``eval/mean_reward`` and ``eval/mean_cost`` (``--metric eval``, the
evaluation callback of ``python -m sb3_cdcem.train``). Monitor CSVs: the episode return ``r`` and the
``episode_cost`` column written by the training command's monitors, as a moving average over ``--window``
episodes, against the cumulative steps.

A run with nothing to plot (no return / cost scalars, no finished episode) is skipped and named in one
warning line on stderr; the command fails only when no run is left. User errors print one line
``... error: ...`` to stderr and exit with status 2 (a bad flag) or 1 (no runs, a missing folder).
"""

from __future__ import annotations

import argparse
import csv
import glob
import os
import re
import sys
from dataclasses import dataclass, field

import numpy as np

from sb3_cdcem.train import OneLineArgumentParser, cli_errors, warn

PROG = "python -m sb3_cdcem.plot"


class EmptyRunError(ValueError):
    """A run folder with nothing to plot: no return / cost scalars, or no finished episode in its monitor files."""


METRIC_KEYS: dict[str, tuple[str, str]] = {
    "rollout": ("rollout/ep_rew_mean", "rollout/ep_cost_mean"),
    "eval": ("eval/mean_reward", "eval/mean_cost"),
}


@dataclass
class Run:
    """One run's curves: ``steps`` (environment steps) with the return and cost at each, shapes ``(T,)``."""

    label: str
    path: str
    steps: np.ndarray
    returns: np.ndarray
    costs: np.ndarray


@dataclass
class Curve:
    """A group's aggregate on a common grid: mean and band of the return and cost, shapes ``(P,)``."""

    label: str
    steps: np.ndarray
    return_mean: np.ndarray
    return_low: np.ndarray
    return_high: np.ndarray
    cost_mean: np.ndarray
    cost_low: np.ndarray
    cost_high: np.ndarray
    n_runs: int
    paths: list[str] = field(default_factory=list)


def _strip_run_id(name: str) -> str:
    return re.sub(r"_\d+$", "", name)


def read_tensorboard_run(path: str, metric: str = "rollout") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return and cost scalars of a TensorBoard run folder.

    The cost is interpolated at the return's steps (both are usually logged together).

    :param path: folder holding ``events.out.tfevents.*`` files
    :param metric: ``"rollout"`` or ``"eval"`` (see :data:`METRIC_KEYS`)
    :return: steps, returns, costs, each of shape ``(T,)``
    :raises EmptyRunError: when the run lacks the return or the cost key (e.g. it has no scalars yet)
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    reward_key, cost_key = METRIC_KEYS[metric]
    accumulator = EventAccumulator(path, size_guidance={"scalars": 0})
    accumulator.Reload()
    tags = accumulator.Tags().get("scalars", [])
    missing = [key for key in (reward_key, cost_key) if key not in tags]
    if missing:
        raise EmptyRunError(f"TensorBoard run {path} has no {', '.join(missing)} (its scalars: {sorted(tags)}); "
                         f"train longer, or use --metric {'eval' if metric == 'rollout' else 'rollout'}.")

    def series(key: str) -> tuple[np.ndarray, np.ndarray]:
        events = accumulator.Scalars(key)
        steps = np.array([e.step for e in events], dtype=np.float64)
        values = np.array([e.value for e in events], dtype=np.float64)
        order = np.argsort(steps, kind="stable")
        return steps[order], values[order]

    steps, returns = series(reward_key)
    cost_steps, cost_values = series(cost_key)
    costs = np.interp(steps, cost_steps, cost_values)
    return steps, returns, costs


def read_monitor_run(path: str, window: int = 10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Episode returns and costs of the ``*.monitor.csv`` files of one folder (parallel envs merged by time).

    :param path: folder holding ``*.monitor.csv`` files
    :param window: episodes of the moving average
    :return: cumulative steps at each episode's end, moving-average returns and costs, each ``(E,)``
    :raises EmptyRunError: when no episode was logged
    :raises ValueError: when the files have no ``episode_cost`` column
    """
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}.")
    rows: list[tuple[float, float, float, float]] = []
    files = sorted(glob.glob(os.path.join(path, "*.monitor.csv")))
    for name in files:
        with open(name, newline="") as handle:
            first = handle.readline()
            if not first.startswith("#"):
                handle.seek(0)
            reader = csv.DictReader(handle)
            if reader.fieldnames is None or "episode_cost" not in reader.fieldnames:
                raise ValueError(f"{name} has no episode_cost column (columns: {reader.fieldnames}); monitor files "
                                 "written by python -m sb3_cdcem.train or "
                                 "sb3_cdcem.common.env_util.make_cost_vec_env have it.")
            for row in reader:
                rows.append((float(row["t"]), float(row["l"]), float(row["r"]), float(row["episode_cost"])))
    if not rows:
        raise EmptyRunError(f"No finished episode in the monitor files of {path}.")
    data = np.array(sorted(rows), dtype=np.float64)
    steps = np.cumsum(data[:, 1])
    kernel = np.ones(window)
    counts = np.convolve(np.ones(len(data)), kernel)[: len(data)]
    returns = np.convolve(data[:, 2], kernel)[: len(data)] / counts
    costs = np.convolve(data[:, 3], kernel)[: len(data)] / counts
    return steps, returns, costs


def find_runs(spec: str, source: str = "auto", metric: str = "rollout", window: int = 10,
              skipped: list[tuple[str, str]] | None = None) -> list[Run]:
    """The runs under ``[LABEL=]DIR``.

    :param spec: a folder, optionally prefixed by ``LABEL=``
    :param source: ``"tensorboard"``, ``"monitor"`` or ``"auto"`` (TensorBoard runs when the folder has any)
    :param metric: TensorBoard keys, see :data:`METRIC_KEYS`
    :param window: moving-average window of monitor runs
    :param skipped: when a list, runs with nothing to plot (:class:`EmptyRunError`) are left out and appended to it
        as ``(path, reason)``; when None they raise
    :return: the runs (possibly none when every run was skipped)
    :raises ValueError: when the folder does not exist or holds no run files
    :raises EmptyRunError: for a run with nothing to plot when ``skipped`` is None
    """
    label, sep, root = spec.partition("=")
    if not sep:
        label, root = "", spec
    if not os.path.isdir(root):
        raise ValueError(f"{root!r} is not a folder (expected [LABEL=]DIR).")
    tb_dirs = sorted({os.path.dirname(p) for p in glob.glob(os.path.join(root, "**", "events.out.tfevents.*"),
                                                           recursive=True)})
    mon_dirs = sorted({os.path.dirname(p) for p in glob.glob(os.path.join(root, "**", "*.monitor.csv"),
                                                            recursive=True)})
    use_tb = source == "tensorboard" or (source == "auto" and tb_dirs)
    run_dirs = tb_dirs if use_tb else mon_dirs
    if not run_dirs:
        kind = "TensorBoard event files" if source == "tensorboard" else (
            "*.monitor.csv files" if source == "monitor" else "TensorBoard event files or *.monitor.csv files")
        raise ValueError(f"No {kind} under {root!r}.")
    runs: list[Run] = []
    for run_dir in run_dirs:
        try:
            if use_tb:
                steps, returns, costs = read_tensorboard_run(run_dir, metric)
            else:
                steps, returns, costs = read_monitor_run(run_dir, window)
        except EmptyRunError as error:
            if skipped is None:
                raise
            skipped.append((run_dir, str(error)))
            continue
        if use_tb:
            name = label or _strip_run_id(os.path.basename(os.path.normpath(run_dir)))
        else:
            parent = os.path.basename(os.path.dirname(os.path.normpath(run_dir)))
            name = label or parent or _strip_run_id(os.path.basename(run_dir))
        runs.append(Run(name, run_dir, steps, returns, costs))
    return runs


def aggregate(runs: list[Run], points: int = 100, spread: str = "std") -> list[Curve]:
    """Group runs by label and average them on a common step grid.

    The grid spans the steps every run of the group covers (the union when they do not overlap); each
    run is linearly interpolated on it.

    :param runs: the runs
    :param points: grid points
    :param spread: ``"std"`` (mean +/- one standard deviation) or ``"minmax"``
    :return: one curve per label, in order of first appearance
    """
    if spread not in ("std", "minmax"):
        raise ValueError(f"spread must be 'std' or 'minmax', got {spread!r}.")
    if points < 2:
        raise ValueError(f"points must be >= 2, got {points}.")
    groups: dict[str, list[Run]] = {}
    for run in runs:
        groups.setdefault(run.label, []).append(run)
    curves = []
    for label, members in groups.items():
        start = max(r.steps[0] for r in members)
        stop = min(r.steps[-1] for r in members)
        if stop <= start:
            start, stop = min(r.steps[0] for r in members), max(r.steps[-1] for r in members)
        grid = np.linspace(start, stop, points) if stop > start else np.array([start])
        rets = np.stack([np.interp(grid, r.steps, r.returns) for r in members])  # R x P
        csts = np.stack([np.interp(grid, r.steps, r.costs) for r in members])  # R x P

        def band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            mean = values.mean(axis=0)
            if spread == "std":
                std = values.std(axis=0)
                return mean, mean - std, mean + std
            return mean, values.min(axis=0), values.max(axis=0)

        curves.append(Curve(label, grid, *band(rets), *band(csts), n_runs=len(members),
                            paths=[r.path for r in members]))
    return curves


def plot_curves(curves: list[Curve], output: str, cost_limit: float | None = None, title: str | None = None) -> str:
    """Write a PNG with the return (top) and the episodic cost (bottom) against environment steps.

    :param curves: the curves of :func:`aggregate`
    :param output: PNG path
    :param cost_limit: drawn as a dashed line on the cost axes (None: no line)
    :param title: figure title
    :return: the output path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_r, ax_c) = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True)
    for k, curve in enumerate(curves):
        color = f"C{k % 10}"
        name = f"{curve.label} ({curve.n_runs} run{'s' if curve.n_runs > 1 else ''})"
        ax_r.plot(curve.steps, curve.return_mean, color=color, label=name)
        ax_c.plot(curve.steps, curve.cost_mean, color=color, label=name)
        if curve.n_runs > 1:
            ax_r.fill_between(curve.steps, curve.return_low, curve.return_high, color=color, alpha=0.2, linewidth=0)
            ax_c.fill_between(curve.steps, curve.cost_low, curve.cost_high, color=color, alpha=0.2, linewidth=0)
    if cost_limit is not None:
        ax_c.axhline(cost_limit, color="k", linestyle="--", linewidth=1, label=f"cost limit {cost_limit:g}")
    ax_r.set_ylabel("episode return")
    ax_c.set_ylabel("episodic cost")
    ax_c.set_xlabel("environment steps")
    ax_r.legend(loc="best", fontsize="small")
    ax_c.legend(loc="best", fontsize="small")
    for ax in (ax_r, ax_c):
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    directory = os.path.dirname(os.path.abspath(output))
    os.makedirs(directory, exist_ok=True)
    fig.savefig(output, dpi=120)
    plt.close(fig)
    return output


def _short_reason(reason: str) -> str:
    """The reason of a skipped run without its path and advice, e.g. ``"no rollout/ep_cost_mean"``."""
    match = re.search(r"has (no [^(;]+?)(?: \(|;|$)", reason)
    if match:
        return match.group(1).strip()
    return "no finished episode" if reason.startswith("No finished episode") else reason


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser of ``python -m sb3_cdcem.plot``."""
    parser = OneLineArgumentParser(prog=PROG,
                                   description="Learning curves (return and cost) of one or more algorithms.")
    parser.add_argument("runs", nargs="+", metavar="[LABEL=]DIR", help="folder(s) of TensorBoard or monitor runs")
    parser.add_argument("-o", "--output", default="learning_curves.png", help="PNG file to write")
    parser.add_argument("--cost-limit", type=float, default=None, help="draw the cost limit as a dashed line")
    parser.add_argument("--source", choices=["auto", "tensorboard", "monitor"], default="auto")
    parser.add_argument("--metric", choices=sorted(METRIC_KEYS), default="rollout", help="TensorBoard keys")
    parser.add_argument("--window", type=int, default=10, help="moving-average episodes (monitor CSVs)")
    parser.add_argument("--points", type=int, default=100, help="points of the common step grid")
    parser.add_argument("--spread", choices=["std", "minmax"], default="std", help="band over seeds")
    parser.add_argument("--title", default=None)
    return parser


def main(argv: list[str] | None = None) -> str:
    """Entry point of ``python -m sb3_cdcem.plot``.

    :param argv: command-line arguments without the program name (default: ``sys.argv[1:]``)
    :return: the PNG path
    """
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    with cli_errors(PROG):
        skipped: list[tuple[str, str]] = []
        runs = [run for spec in args.runs
                for run in find_runs(spec, args.source, args.metric, args.window, skipped=skipped)]
        if not runs:
            reasons = "; ".join(reason for _, reason in skipped)
            raise ValueError(f"Nothing to plot: every run was empty ({reasons}).")
        if skipped:
            warn(PROG, f"skipped {len(skipped)} run(s) with nothing to plot: "
                 + "; ".join(f"{path} ({_short_reason(reason)})" for path, reason in skipped))
        curves = aggregate(runs, args.points, args.spread)
        output = plot_curves(curves, args.output, args.cost_limit, args.title)
    for curve in curves:
        print(f"{curve.label}: {curve.n_runs} run(s), steps {curve.steps[0]:.0f}-{curve.steps[-1]:.0f}, "
              f"final return {curve.return_mean[-1]:.3f}, final cost {curve.cost_mean[-1]:.3f}")
    print(f"Wrote {output}")
    return output


if __name__ == "__main__":
    main()
