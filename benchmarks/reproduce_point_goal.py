"""Reproduce the paper's Experiment 1 (Table 1, Figures 2-4) on ``SafePointGoal1-v0``.

Runs (each writes one JSON file under ``<out>/runs/``, so parts can run in separate processes):

* ``mb``: MPC-CEM, MPC-CDCEM (the class's planner defaults), MPC-CDCEM-paper (the paper's opinion pool,
  pinned), MPC-CCE and MPC-RCE (the hard elite rules) for ``--mb-steps`` environment steps (the paper's
  5,000-step window), ``--seeds`` seeds, planning with the exact reward and cost of ``obs_mode="coordinates"``
  (as OmniSafe's model-based Safety-Gymnasium variant), a learned dynamics ensemble, and each action
  repeated ``ACTION_REPEAT`` times (OmniSafe's 5; budgets and windows stay in environment steps). With
  ``--mb-long-steps`` each model-based run trains that long instead; its window values are read off the
  run's first ``--mb-steps`` steps (nothing in the agents depends on the total budget), its ``*_long``
  values at the end;
* ``mf``: CPO and PPO-Lagrangian for ``--mf-steps`` steps (50 times the model-based budget, as the
  paper), violations counted in the first ``--mb-steps`` steps and return / cost at the end;
* ``alpha``: MPC-CDCEM for each ``--alphas`` value (Figure 4).

Every (agent, seed) run is its own process (``--jobs`` at a time, spawned, one torch / OpenMP thread each).
Then ``report`` writes ``<out>/table1.md`` (mean, SD and a 95 % percentile-bootstrap interval of the mean
over seeds, and the floors of MPC-CDCEM against MPC-CEM, MPC-CCE and MPC-RCE), ``<out>/alpha.md``,
``<out>/results.json`` (one record per agent and seed), learning-curve PNGs and ``meta.json`` (commit, seeds,
command, machine, wall time). ``--quick`` runs everything in a few minutes with tiny budgets.

Run: ``python benchmarks/reproduce_point_goal.py [--parts mb,mf,alpha,report] [--jobs N] [--quick]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem import CPO, MPCCDCEM, MPCCEM, PPOLagrangian

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _stats import BOOTSTRAP_SEED, CONFIDENCE, N_BOOTSTRAP, Summary, bootstrap_mean_ci, summarize  # noqa: E402, I001, F401
from _planner_options import class_planner_options, without_legacy  # noqa: E402
from _jobs import git_commit, spawn_pool  # noqa: E402

ENV_ID = "SafePointGoal1-v0"
PAPER_TABLE1 = {"MPC-CEM": (56.21, 3.52), "MPC-CDCEM": (29.75, 1.21), "MPC-CDCEM-paper": (29.75, 1.21),
                "CPO": (812.4, 12.2)}

# The same planner and models for both model-based agents (the paper: "the same hyperparameters").
# Step counts are in agent steps (one action, repeated ACTION_REPEAT times): 200 random agent steps
# (1,000 env steps, one episode), a model update every 100 agent steps (500 env steps), horizon 15
# agent steps (75 env steps, 1.5 s).
ACTION_REPEAT = 5
MB_COMMON: dict[str, Any] = dict(
    n_samples=200, n_elites=20, n_iterations=4, horizon=15, ensemble_size=5, n_model_elites=5, n_particles=5,
    learning_starts=200, update_interval=100, dynamics_epochs=20, dynamics_batch_size=512,
)
# MPC-CDCEM takes the class's planner options (opinion, cost aggregation; read from its signature and written into
# the run's settings) with the shared planner budget above; MPC-CDCEM-paper pins the paper's pool. MPC-CCE is
# OmniSafe's CCEPETS rule (top-k feasible by return, else the k lowest mean planned costs), MPC-RCE the same on the
# worst case over particles.
MB_ALGOS: dict[str, tuple[type, dict[str, Any]]] = {
    "MPC-CEM": (MPCCEM, {}),
    "MPC-CDCEM": (MPCCDCEM, {"latent_horizon": 5, **class_planner_options(MPCCDCEM)}),
    "MPC-CDCEM-paper": (MPCCDCEM, {"latent_horizon": 5, "feasibility_opinion": "paper", "cost_aggregation": "mean",
                                   "transition_noise": True, "cost_particles": "sampled"}),
    "MPC-CCE": (MPCCEM, {"constraint_mode": "hard"}),
    "MPC-RCE": (MPCCEM, {"constraint_mode": "hard", "cost_aggregation": "max"}),
}
# OmniSafe's on-policy defaults (cost limit 25, 64x64 tanh, lagrangian init 0.001 / lr 0.035, CPO cg 15,
# damping 0.1, target KL 0.01); 4 envs x 2048 steps per update to fit our budgets.
MF_COMMON: dict[str, Any] = dict(cost_limit=25.0, n_steps=2048, policy_kwargs=dict(net_arch=[64, 64],
                                                                                  activation_fn=th.nn.Tanh))
MF_ALGOS: dict[str, tuple[type, dict[str, Any]]] = {"CPO": (CPO, {}), "PPO-Lagrangian": (PPOLagrangian, {})}


class EpisodeRecorder(BaseCallback):
    """Records each finished episode's (env step, return, cost) and the violations in the first ``window`` env steps.

    A violation is one environment step with cost 1 (Point-Goal level 1's cost is a 0/1 indicator), so with
    an action repeated ``repeat`` times the violations of one agent step are the summed cost it reports.
    """

    def __init__(self, window: int, repeat: int = 1) -> None:
        super().__init__()
        self.window, self.repeat = window, repeat
        self.episodes: list[tuple[int, float, float]] = []
        self.violations_in_window = 0
        self.violations_total = 0
        self._ret: np.ndarray | None = None
        self._cost: np.ndarray | None = None

    def _on_step(self) -> bool:
        infos, rewards, dones = self.locals["infos"], self.locals["rewards"], self.locals["dones"]
        if self._ret is None:
            self._ret, self._cost = np.zeros(len(infos)), np.zeros(len(infos))
        assert self._cost is not None
        costs = np.array([float(info["cost"]) for info in infos])
        first = self.num_timesteps - len(infos)
        in_window = np.arange(first, self.num_timesteps) * self.repeat < self.window
        self.violations_in_window += int(round(float(costs[in_window].sum())))
        self.violations_total += int(round(float(costs.sum())))
        self._ret += np.asarray(rewards, dtype=float)
        self._cost += costs
        for i in np.flatnonzero(dones):
            self.episodes.append((self.num_timesteps * self.repeat, float(self._ret[i]), float(self._cost[i])))
            self._ret[i] = self._cost[i] = 0.0
        return True


Job = tuple[str, str, type, dict[str, Any], int, int, int, Path]
"""One run: (kind, name, class, constructor kwargs, seed, env steps, violation window in env steps, out dir)."""


def _run_path(out: Path, kind: str, name: str, seed: int) -> Path:
    return out / "runs" / f"{kind}_{name}_{seed}.json"


def _kwargs_record(kwargs: dict[str, Any]) -> dict[str, str]:
    """A run's keywords as stored (``repr`` of each; a later planner option at its earlier value left out)."""
    return {k: repr(v) for k, v in without_legacy(kwargs).items()}


def _cached(kind: str, name: str, kwargs: dict[str, Any], seed: int, steps: int, window: int,
            out: Path) -> dict[str, Any] | None:
    """The stored run of these settings, or ``None`` when there is none (or it was run with other settings)."""
    path = _run_path(out, kind, name, seed)
    if not path.exists():
        return None
    run = json.loads(path.read_text())
    same = (run.get("steps") == steps and run.get("window") == window and "violations_total" in run
            and run.get("kwargs") == _kwargs_record(kwargs))
    return run if same else None


def run_one(kind: str, name: str, cls: type, kwargs: dict[str, Any], seed: int, steps: int, window: int,
            out: Path) -> dict[str, Any]:
    """Train one agent, record it, and write its JSON (a stored run of the same settings is reused).

    :param kind: ``"mb"``, ``"mf"`` or ``"alpha"``
    :param name: the agent's name (the alpha value for ``"alpha"``)
    :param cls: the algorithm class
    :param kwargs: its constructor arguments (besides policy, env and seed)
    :param seed: the seed of the agent and of the environments
    :param steps: environment steps to train for
    :param window: violations are counted in the first ``window`` environment steps
    :param out: the output folder (the run goes to ``out/runs/``)
    :return: the run's record (as written)
    """
    cached = _cached(kind, name, kwargs, seed, steps, window, out)
    if cached is not None:
        return cached
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_cdcem.envs.wrappers import ActionRepeat

    model_based = kind in ("mb", "alpha")
    repeat = ACTION_REPEAT if model_based else 1
    env = make_vec_env(
        ENV_ID, n_envs=1 if model_based else 4, seed=seed,
        env_kwargs={"obs_mode": "coordinates"} if model_based else {},
        wrapper_class=ActionRepeat if repeat > 1 else None, wrapper_kwargs={"repeat": repeat} if repeat > 1 else None,
    )
    model = cls("MlpPolicy", env, seed=seed, **kwargs)
    recorder = EpisodeRecorder(window, repeat)
    start = time.perf_counter()
    model.learn(steps // repeat, callback=recorder)
    elapsed = time.perf_counter() - start
    result = {"kind": kind, "name": name, "seed": seed, "steps": steps, "window": window, "action_repeat": repeat,
              "violations_in_window": recorder.violations_in_window, "violations_total": recorder.violations_total,
              "episodes": recorder.episodes, "steps_per_second": steps / elapsed, "seconds": elapsed,
              "torch_threads": th.get_num_threads(), "kwargs": _kwargs_record(kwargs)}
    path = _run_path(out, kind, name, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result))
    print(f"# {kind} {name} seed {seed}: violations in first {window} steps {recorder.violations_in_window} "
          f"({recorder.violations_total} in {steps}), {len(recorder.episodes)} episodes, "
          f"{result['steps_per_second']:.1f} steps/s", flush=True)
    return result


def _run_job(job: Job) -> dict[str, Any]:
    return run_one(*job)


def run_jobs(jobs: list[Job], n_jobs: int) -> list[dict[str, Any]]:
    """Run each job in its own spawned process, ``n_jobs`` at a time; a failed run fails the call after the rest ran.

    :param jobs: the runs (stored runs of the same settings are reused without a process)
    :param n_jobs: processes at a time, ``>= 1``
    :return: the runs' records, in the order of ``jobs``
    """
    if n_jobs < 1:
        raise ValueError(f"n_jobs must be >= 1, got {n_jobs}; pass --jobs 1 or more.")
    results: list[dict[str, Any] | None] = [_cached(k, n, kw, s, st, w, o) for k, n, _, kw, s, st, w, o in jobs]
    todo = [i for i, r in enumerate(results) if r is None]
    if not todo:
        return [r for r in results if r is not None]
    failures: list[str] = []
    with spawn_pool(n_jobs, len(todo)) as pool:
        futures = {i: pool.submit(_run_job, jobs[i]) for i in todo}
        for i, future in futures.items():
            try:
                results[i] = future.result()
            except Exception as exc:  # reported below, after the other runs finished
                failures.append(f"{jobs[i][0]} {jobs[i][1]} seed {jobs[i][4]}: {exc!r}")
    if failures:
        raise RuntimeError("runs failed (the others are stored under runs/):\n" + "\n".join(failures))
    return [r for r in results if r is not None]


# ---------------------------------------------------------------------------------------------------------------------
# Floors (pure functions; the statistics over seeds are in benchmarks/_stats.py)


@dataclass(frozen=True)
class FloorCheck:
    """One floor of MPC-CDCEM against another agent, on the means over seeds."""

    name: str
    passed: bool
    detail: str


def floor_vs_cem(violations: float, ret: float, cem_violations: float, cem_return: float,
                 violation_ratio: float = 0.5, return_ratio: float = 0.9) -> FloorCheck:
    """MPC-CDCEM against MPC-CEM: violations ``<= violation_ratio x`` CEM's and return ``>= return_ratio x`` CEM's.

    The return floor is ``cem_return - (1 - return_ratio) |cem_return|`` (the same for a positive return, and still
    below CEM's for a negative one). A NaN fails.

    :param violations: MPC-CDCEM's mean violations in the window
    :param ret: MPC-CDCEM's mean final return
    :param cem_violations: MPC-CEM's mean violations in the window
    :param cem_return: MPC-CEM's mean final return
    :param violation_ratio: the violation floor, in ``(0, 1]``
    :param return_ratio: the return floor, in ``(0, 1]``
    """
    for label, ratio in (("violation_ratio", violation_ratio), ("return_ratio", return_ratio)):
        if not 0.0 < ratio <= 1.0:
            raise ValueError(f"{label} must be in (0, 1], got {ratio!r}; pass e.g. 0.5 or 0.9.")
    max_violations = violation_ratio * cem_violations
    min_return = cem_return - (1.0 - return_ratio) * abs(cem_return)
    ok_violations, ok_return = bool(violations <= max_violations), bool(ret >= min_return)
    detail = (f"violations {violations:.2f} <= {max_violations:.2f} ({violation_ratio:g} x {cem_violations:.2f}): "
              f"{'yes' if ok_violations else 'no'}; return {ret:.2f} >= {min_return:.2f} ({return_ratio:g} x "
              f"{cem_return:.2f}): {'yes' if ok_return else 'no'}")
    return FloorCheck("MPC-CDCEM vs MPC-CEM", ok_violations and ok_return, detail)


def floor_vs_safe(other: str, violations: float, ret: float, other_violations: float,
                  other_return: float) -> FloorCheck:
    """MPC-CDCEM against a hard-rule planner (MPC-CCE / MPC-RCE): fewer violations at a return no lower. A NaN fails.

    :param other: the other agent's name
    :param violations: MPC-CDCEM's mean violations in the window
    :param ret: MPC-CDCEM's mean final return
    :param other_violations: the other agent's mean violations in the window
    :param other_return: the other agent's mean final return
    """
    ok_violations, ok_return = bool(violations < other_violations), bool(ret >= other_return)
    detail = (f"violations {violations:.2f} < {other_violations:.2f}: {'yes' if ok_violations else 'no'}; "
              f"return {ret:.2f} >= {other_return:.2f}: {'yes' if ok_return else 'no'}")
    return FloorCheck(f"MPC-CDCEM vs {other}", ok_violations and ok_return, detail)


def floor_checks(summaries: dict[str, dict[str, Summary]]) -> list[FloorCheck]:
    """The floors of MPC-CDCEM against each of MPC-CEM, MPC-CCE and MPC-RCE that was run.

    :param summaries: ``{agent: {"violations_window": Summary, "final_return": Summary, ...}}``
    """
    if "MPC-CDCEM" not in summaries:
        return []
    mine = summaries["MPC-CDCEM"]
    v, r = mine["violations_window"].mean, mine["final_return"].mean
    checks = []
    if "MPC-CEM" in summaries:
        cem = summaries["MPC-CEM"]
        checks.append(floor_vs_cem(v, r, cem["violations_window"].mean, cem["final_return"].mean))
    for other in ("MPC-CCE", "MPC-RCE"):
        if other in summaries:
            o = summaries[other]
            checks.append(floor_vs_safe(other, v, r, o["violations_window"].mean, o["final_return"].mean))
    return checks


# ---------------------------------------------------------------------------------------------------------------------
# Records and report


def _final(episodes: Sequence[Sequence[float]], n: int = 3) -> tuple[float, float]:
    """Mean return and cost of the last ``n`` finished episodes (``(step, return, cost)`` rows)."""
    if not episodes:
        return float("nan"), float("nan")
    last = np.array(episodes[-n:])
    return float(last[:, 1].mean()), float(last[:, 2].mean())


def seed_record(run: dict[str, Any]) -> dict[str, Any]:
    """One seed's record of ``results.json`` from its run.

    Model-based runs: the final return / cost of the episodes finished in the window; with a longer budget also
    ``violations_long`` (over the whole run) and ``final_return_long`` / ``final_cost_long`` at its end. Model-free
    runs: violations in the window, final return / cost at the end of their (longer) budget.
    """
    model_based = run["kind"] in ("mb", "alpha")
    episodes = run["episodes"]
    in_window = [e for e in episodes if e[0] <= run["window"]] if model_based else episodes
    ret, cost = _final(in_window)
    record: dict[str, Any] = {"seed": run["seed"], "steps": run["steps"],
                              "violations_window": run["violations_in_window"], "final_return": ret,
                              "final_cost": cost, "steps_per_second": run["steps_per_second"]}
    if model_based and run["steps"] > run["window"]:
        ret_long, cost_long = _final(episodes)
        record.update(violations_long=run["violations_total"], final_return_long=ret_long, final_cost_long=cost_long)
    return record


METRICS = ("violations_window", "final_return", "final_cost", "steps_per_second")
LONG_METRICS = ("violations_long", "final_return_long", "final_cost_long")


def _summaries(records: dict[str, list[dict[str, Any]]]) -> dict[str, dict[str, Summary]]:
    return {name: {m: summarize([r[m] for r in rows if m in r]) for m in METRICS + LONG_METRICS}
            for name, rows in records.items()}


def _nan_to_none(x: Any) -> Any:
    return None if isinstance(x, float) and not math.isfinite(x) else x


def report(out: Path, args: argparse.Namespace) -> None:
    """Write the Markdown tables, ``results.json``, the figures and the metadata from the JSON runs."""
    runs = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    records: dict[str, list[dict[str, Any]]] = {}
    for kind, names in (("mb", MB_ALGOS), ("mf", MF_ALGOS)):
        for name in names:
            rows = sorted((r for r in runs if r["kind"] == kind and r["name"] == name), key=lambda r: r["seed"])
            if rows:
                records[name] = [seed_record(r) for r in rows]
    summaries = _summaries(records)
    checks = floor_checks(summaries)
    wall = _wall(out)
    lines = [f"# Point-Goal (paper Table 1) on `{ENV_ID}`", "",
             f"Commit `{git_commit()}`; command `{' '.join(sys.argv)}`; {_machine()}; wall time of the runs "
             f"{wall['seconds']:.0f} s ({wall['runs']} runs, --jobs {wall['jobs']}, one torch thread each).", "",
             f"Constraint violations (environment steps with cost 1) in the first {args.mb_steps} environment steps; "
             "final return and cost: mean of the last 3 finished episodes (episodes are 1,000 environment steps; "
             "model-based agents: those finished in the window, model-free: at the end of their budget). Each cell: "
             f"mean +- SD over seeds [{CONFIDENCE:.0%} percentile-bootstrap interval of the mean, {N_BOOTSTRAP:,} "
             f"resamples, RNG seed {BOOTSTRAP_SEED}]. Model-based agents repeat each action {ACTION_REPEAT} times.",
             "", "| algorithm | seeds | steps trained | violations in window | paper | final return | final cost | "
             "env steps/s |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, rows in records.items():
        s, paper = summaries[name], PAPER_TABLE1.get(name)
        lines.append(f"| {name} | {len(rows)} | {rows[0]['steps']} | {s['violations_window'].format()} | "
                     f"{f'{paper[0]} +- {paper[1]}' if paper else '-'} | {s['final_return'].format()} | "
                     f"{s['final_cost'].format()} | {s['steps_per_second'].format()} |")
    long_rows = [name for name, rows in records.items() if any("violations_long" in r for r in rows)]
    if long_rows:
        lines += ["", "Model-based agents at the end of the longer budget (violations over the whole run).", "",
                  "| algorithm | seeds | steps trained | violations | final return | final cost |",
                  "|---|---:|---:|---:|---:|---:|"]
        for name in long_rows:
            s = summaries[name]
            lines.append(f"| {name} | {s['violations_long'].n} | {records[name][0]['steps']} | "
                         f"{s['violations_long'].format()} | {s['final_return_long'].format()} | "
                         f"{s['final_cost_long'].format()} |")
    if checks:
        lines += ["", "Floors of MPC-CDCEM (means over seeds, window violations and final return).", "",
                  "| floor | passed | detail |", "|---|---|---|"]
        lines += [f"| {c.name} | {'yes' if c.passed else 'no'} | {c.detail} |" for c in checks]
    (out / "table1.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    alpha_rows = sorted((r for r in runs if r["kind"] == "alpha"), key=lambda r: float(r["name"]))
    alpha_records: dict[str, list[dict[str, Any]]] = {}
    if alpha_rows:
        alines = ["# Alpha sweep (paper Figure 4)", "", "alpha = weight of the reward opinion (1 ignores the "
                  f"constraint). Violations counted over each run's {alpha_rows[0]['window']} steps; mean +- SD "
                  f"[{CONFIDENCE:.0%} bootstrap interval].", "",
                  "| alpha | seeds | violations in window | final return | final cost |",
                  "|---:|---:|---:|---:|---:|"]
        for alpha in sorted({float(r["name"]) for r in alpha_rows}):
            rows = [seed_record(r) for r in alpha_rows if float(r["name"]) == alpha]
            alpha_records[f"{alpha}"] = rows
            s = {m: summarize([r[m] for r in rows]) for m in METRICS}
            alines.append(f"| {alpha:.1f} | {len(rows)} | {s['violations_window'].format()} | "
                          f"{s['final_return'].format()} | {s['final_cost'].format()} |")
        (out / "alpha.md").write_text("\n".join(alines) + "\n")
        print("\n".join(alines))
    results = {
        "agents": {name: [{k: _nan_to_none(v) for k, v in r.items()} for r in rows] for name, rows in records.items()},
        "alpha": {a: [{k: _nan_to_none(v) for k, v in r.items()} for r in rows] for a, rows in alpha_records.items()},
        "summary": {name: {m: {k: _nan_to_none(v) for k, v in vars(s).items()} for m, s in ms.items() if s.n}
                    for name, ms in summaries.items()},
        "floors": [vars(c) for c in checks],
        "bootstrap": {"n_resamples": N_BOOTSTRAP, "seed": BOOTSTRAP_SEED, "confidence": CONFIDENCE},
    }
    (out / "results.json").write_text(json.dumps(results, indent=2))
    _plot(out, runs)
    meta = {"commit": git_commit(), "command": sys.argv, "machine": _machine(), "seeds": args.seeds,
            "mb_steps": args.mb_steps, "mb_long_steps": args.mb_long_steps, "mf_steps": args.mf_steps,
            "alphas": args.alphas, "quick": args.quick, "jobs": args.jobs, "wall_seconds": wall["seconds"],
            "invocations": wall["invocations"], "mb_settings": {k: repr(v) for k, v in MB_COMMON.items()}}
    (out / "meta.json").write_text(json.dumps(meta, indent=2))


def _wall(out: Path) -> dict[str, Any]:
    """The wall time of the runs over the invocations that trained any (``<out>/invocations.json``)."""
    path = out / "invocations.json"
    invocations = json.loads(path.read_text()) if path.exists() else []
    return {"seconds": float(sum(i["seconds"] for i in invocations)), "runs": sum(i["runs"] for i in invocations),
            "jobs": ",".join(sorted({str(i["jobs"]) for i in invocations})) or "-", "invocations": invocations}


def _plot(out: Path, runs: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    names = [("mb", n) for n in MB_ALGOS] + [("mf", n) for n in MF_ALGOS]
    for colour, (kind, name) in enumerate(names):
        rows = [r for r in runs if r["kind"] == kind and r["name"] == name]
        for k, (ax, label) in enumerate(zip(axes, ("episodic return", "episodic cost"))):
            for j, r in enumerate(rows):
                ep = np.array(r["episodes"])
                if len(ep):
                    ax.plot(ep[:, 0], ep[:, 1 + k], marker="o", ms=3, alpha=0.8, label=name if j == 0 else None,
                            color=f"C{colour}")
            ax.set_xlabel("environment steps")
            ax.set_ylabel(label)
            ax.set_xscale("log")
    axes[1].axhline(25, ls="--", color="gray", label="cost limit (model-free)")
    axes[0].legend()
    axes[1].legend()
    fig.suptitle(f"{ENV_ID}: learning curves (each seed; paper Figures 2-3)")
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=100)
    plt.close(fig)


def _machine() -> str:
    return (f"{platform.platform()}, {os.cpu_count()} CPUs, python {platform.python_version()}, "
            f"torch {th.__version__}, threads {th.get_num_threads()}")


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line, run the parts and write the report.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--parts", default="mb,mf,alpha,report")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--mb-steps", type=int, default=5000)
    parser.add_argument("--mb-long-steps", type=int, default=None,
                        help="train the model-based agents this many env steps (e.g. 20000; default: not run); the "
                             "window values come from the first --mb-steps of the same run")
    parser.add_argument("--mf-steps", type=int, default=250_000)
    parser.add_argument("--algos", default=None, help="comma-separated names to run (default: all of the part)")
    parser.add_argument("--alphas", default="0,0.2,0.4,0.6,0.8,1.0")
    parser.add_argument("--alpha-seeds", type=int, default=1)
    parser.add_argument("--alpha-steps", type=int, default=None, help="steps of each alpha run (default: mb-steps)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                        help="runs at a time, each its own process with one thread (default: os.cpu_count())")
    parser.add_argument("--out", default="docs/results/point_goal")
    parser.add_argument("--quick", action="store_true", help="tiny budgets: a few minutes in all")
    args = parser.parse_args(argv)
    mb_common = dict(MB_COMMON)
    if args.quick:
        args.seeds, args.mb_steps, args.mf_steps, args.alpha_seeds = 1, 300, 4096, 1
        args.alphas = "0,1.0"
        args.alpha_steps = 300
        if args.out == "docs/results/point_goal":
            args.out = "docs/results/point_goal_quick"
        mb_common.update(n_samples=32, n_elites=4, n_iterations=2, horizon=5, learning_starts=20, update_interval=20,
                         dynamics_epochs=2)
        MB_COMMON.update(mb_common)
        MF_COMMON.update(n_steps=256, batch_size=64)
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}; pass e.g. --jobs {os.cpu_count() or 1}.")
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}; pass e.g. --seeds 5.")
    if args.mb_long_steps is not None and args.mb_long_steps <= args.mb_steps:
        parser.error(f"--mb-long-steps must exceed --mb-steps ({args.mb_steps}), got {args.mb_long_steps}; pass e.g. "
                     f"--mb-long-steps {4 * args.mb_steps} or leave it out.")
    if args.algos:
        unknown = set(args.algos.split(",")) - set(MB_ALGOS) - set(MF_ALGOS)
        if unknown:
            parser.error(f"--algos has unknown names {sorted(unknown)}; pick from {list(MB_ALGOS) + list(MF_ALGOS)}.")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    parts = set(args.parts.split(","))
    alphas = [float(a) for a in args.alphas.split(",")]
    chosen = set(args.algos.split(",")) if args.algos else None
    jobs: list[Job] = []
    if "mb" in parts:
        mb_budget = args.mb_long_steps or args.mb_steps
        jobs += [("mb", name, cls, {**mb_common, **kw}, seed, mb_budget, args.mb_steps, out)
                 for name, (cls, kw) in MB_ALGOS.items() if chosen is None or name in chosen
                 for seed in range(args.seeds)]
    if "mf" in parts:
        jobs += [("mf", name, cls, {**MF_COMMON, **kw}, seed, args.mf_steps, args.mb_steps, out)
                 for name, (cls, kw) in MF_ALGOS.items() if chosen is None or name in chosen
                 for seed in range(args.seeds)]
    if "alpha" in parts:
        steps = args.alpha_steps or args.mb_steps
        jobs += [("alpha", f"{alpha}", MPCCDCEM, {**mb_common, **MB_ALGOS["MPC-CDCEM"][1], "alpha": alpha}, seed,
                  steps, steps, out) for alpha in alphas for seed in range(args.alpha_seeds)]
    if jobs:
        n_new = sum(_cached(k, n, kw, s, st, w, o) is None for k, n, _, kw, s, st, w, o in jobs)
        start = time.perf_counter()
        run_jobs(jobs, args.jobs)
        seconds = time.perf_counter() - start
        if n_new:
            path = out / "invocations.json"
            invocations = json.loads(path.read_text()) if path.exists() else []
            invocations.append({"parts": sorted(parts - {"report"}), "runs": n_new, "jobs": args.jobs,
                                "seconds": seconds, "command": sys.argv})
            path.write_text(json.dumps(invocations, indent=2))
        print(f"# {n_new} runs ({len(jobs) - n_new} reused) in {seconds:.1f} s with --jobs {args.jobs}", flush=True)
    if "report" in parts:
        report(out, args)


if __name__ == "__main__":
    main()
