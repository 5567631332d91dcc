"""Where the Point-Goal violations and return of the model-based agents come from, read off stored runs.

``benchmarks/reproduce_point_goal.py`` counts violations over the whole 5,000-step window, and every model-based
run starts with ``learning_starts x ACTION_REPEAT`` random environment steps (1,000: the whole first episode),
which are the same for every agent of a seed. This script splits each run, from its stored episodes
(``(end step, return, cost)`` rows of 1,000-step episodes), into:

* the violations of the random phase (the episodes that end within it) and of the planning phase (the rest of
  the window), and the planning-phase ratio of each agent to MPC-CEM;
* the return of the planning phase's episodes, and of those among them with no cost at all: an agent that is
  slower even where it meets no hazard loses return to its planner, not to detours;
* with ``alpha = 1`` runs of MPC-CDCEM (the ``alpha`` part, ``alpha_1.0_<seed>.json``: the same latent planner
  and decoder with the constraint ignored), how much return the latent planner alone gives.

It runs nothing: ``python benchmarks/point_goal_breakdown.py --runs docs/results/point_goal/runs``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reproduce_point_goal as R  # noqa: E402  (a sibling script: its settings and helpers)

#: The agents read, in the table's order; ``MPC-CDCEM alpha=1`` is the ``alpha`` part's ``alpha = 1`` runs.
AGENTS = ("MPC-CEM", "MPC-CDCEM", "MPC-CDCEM-paper", "MPC-CCE", "MPC-RCE", "MPC-CDCEM alpha=1")
ALPHA_ONE = "MPC-CDCEM alpha=1"


def random_steps() -> int:
    """Environment steps before the planner acts: ``learning_starts`` agent steps, each repeated."""
    return int(R.MB_COMMON["learning_starts"]) * R.ACTION_REPEAT


def split_run(run: dict[str, Any], random_end: int) -> dict[str, Any]:
    """One run's violations and returns, split at the end of the random phase.

    :param run: a stored model-based run (``episodes``: ``(end step, return, cost)`` rows; ``window``;
        ``violations_in_window``)
    :param random_end: the last environment step of the random phase
    :return: ``violations_window``, ``violations_random`` (cost of the episodes ending within the random phase),
        ``violations_planning`` (the rest of the window), ``planning_return`` (mean return of the window's
        episodes after the random phase), ``zero_cost_returns`` (the returns of those with no cost) and
        ``final_return`` (as the reproduction's table)
    :raises ValueError: when an episode straddles the end of the random phase (the split would be ambiguous)
    """
    window = run["window"]
    episodes = [e for e in run["episodes"] if e[0] <= window]
    starts = [0] + [int(e[0]) for e in episodes[:-1]]
    for start, (end, _, _) in zip(starts, episodes):
        if start < random_end < end:
            raise ValueError(f"an episode runs from step {start} to {end}, across the end of the random phase "
                             f"({random_end}); this split needs episodes that end with it.")
    random_cost = float(sum(e[2] for e in episodes if e[0] <= random_end))
    planning = [e for e in episodes if e[0] > random_end]
    return {"seed": run["seed"], "violations_window": float(run["violations_in_window"]),
            "violations_random": random_cost,
            "violations_planning": float(run["violations_in_window"]) - random_cost,
            "planning_return": float(np.mean([e[1] for e in planning])) if planning else float("nan"),
            "zero_cost_returns": [float(e[1]) for e in planning if e[2] == 0],
            "final_return": R.seed_record(run)["final_return"]}


def load(runs_dir: Path) -> dict[str, list[dict[str, Any]]]:
    """The stored model-based runs by agent (sorted by seed), and the ``alpha = 1`` runs as :data:`ALPHA_ONE`."""
    out: dict[str, list[dict[str, Any]]] = {}
    for path in sorted(runs_dir.glob("*.json")):
        run = json.loads(path.read_text())
        if run.get("kind") == "mb" and run.get("name") in AGENTS:
            out.setdefault(run["name"], []).append(run)
        elif run.get("kind") == "alpha" and float(run["name"]) == 1.0:  # named by its alpha
            out.setdefault(ALPHA_ONE, []).append(run)
    return {name: sorted(rows, key=lambda r: r["seed"]) for name, rows in out.items()}


def table(runs: dict[str, list[dict[str, Any]]], random_end: int) -> str:
    """The Markdown table: per agent the means over seeds, and the planning-phase violations against MPC-CEM's."""
    split = {name: [split_run(r, random_end) for r in rows] for name, rows in runs.items()}
    cem = split.get("MPC-CEM")
    cem_planning = float(np.mean([s["violations_planning"] for s in cem])) if cem else float("nan")
    cem_window = float(np.mean([s["violations_window"] for s in cem])) if cem else float("nan")
    lines = [f"Random phase: the first {random_end} environment steps (the same actions for every agent of a seed).",
             "", "| agent | seeds | violations in window (/ MPC-CEM) | of which random phase | planning phase "
             "(/ MPC-CEM) | return of the planning-phase episodes | zero-cost episodes: n, mean return | final "
             "return |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name in AGENTS:
        if name not in split:
            continue
        rows = split[name]
        window = float(np.mean([s["violations_window"] for s in rows]))
        planning = float(np.mean([s["violations_planning"] for s in rows]))
        zero = [x for s in rows for x in s["zero_cost_returns"]]
        zero_cell = f"{len(zero)}, {np.mean(zero):.2f}" if zero else "0, -"
        lines.append(f"| {name} | {len(rows)} | {window:.1f} ({window / cem_window:.2f}) | "
                     f"{np.mean([s['violations_random'] for s in rows]):.1f} | {planning:.1f} "
                     f"({planning / cem_planning:.2f}) | {np.nanmean([s['planning_return'] for s in rows]):.2f} | "
                     f"{zero_cell} | {np.mean([s['final_return'] for s in rows]):.2f} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> str:
    """Print (and return) the breakdown of the runs in ``--runs``."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    default = Path(__file__).resolve().parents[1] / "docs" / "results" / "point_goal" / "runs"
    parser.add_argument("--runs", type=Path, default=default, help="the reproduction's runs/ folder")
    args = parser.parse_args(argv)
    runs = load(args.runs)
    if not runs:
        parser.error(f"no model-based runs in {args.runs}; pass the runs/ folder of reproduce_point_goal.py.")
    text = table(runs, random_steps())
    print(text)
    return text


if __name__ == "__main__":
    main()
