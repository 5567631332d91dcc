"""Choose MPC-CDCEM's planner defaults on selection tasks that are NOT the paper's (Point-Goal, building).

Agents, each trained for a short budget on ``SafeHazardPoint-v0`` and ``SafeHalfCheetahVelocity-v1`` with the
same models and planner budget (horizon, iterations, particles), seeds as parallel processes:

* ``MPC-CEM``: the unconstrained baseline (hard top-k on the planned return, 500 samples / 50 elites);
* ``CDCEM-{paper,ranked}-{mean,q90}-{500,100}``: MPC-CDCEM with ``feasibility_opinion`` "paper" (Eq. 3) or
  "ranked" (soft CCE), ``cost_aggregation`` "mean" or "quantile" (``cost_quantile`` 0.9) over the particles,
  and 500 samples / 50 elites or 100 samples / 10 elites (the cost check). ``CDCEM-paper-mean-500`` was the
  default before the first round, ``CDCEM-ranked-q90-100`` is the one it chose;
* ``CDCEM-ranked-q90-100-members`` (the second round): ``CDCEM-ranked-q90-100`` with ``transition_noise=False``,
  so that its particles follow the ensemble members' mean paths and the 0.9-quantile cost is a near worst case over
  members (the models' disagreement) rather than over sampled transition noise;
* ``CDCEM-ranked-q90-100-membercost`` (the third round): ``CDCEM-ranked-q90-100`` with ``cost_particles="members"``:
  the return on the sampled particles as the default, the cost (0.9-quantile) on the members' mean paths.

Per agent and task it reports, mean +- SD over seeds: violations during training (env steps with cost > 0),
the final return (mean return of the last ``final_episodes`` training episodes), the final episode cost (the
same episodes), and seconds per env step (wall time of ``learn`` / env steps).

DECISION RULE (fixed before any run):

1. Per task, a variant's *return ratio* is ``1 + (R_variant - R_CEM) / |R_CEM|`` (= ``R_variant / R_CEM`` when
   MPC-CEM's mean final return ``R_CEM`` is positive; ``|R_CEM|`` is taken as 1 if it is 0) and its
   *violation ratio* is ``V_variant / V_CEM`` (mean training violations over seeds; with ``V_CEM = 0`` the
   ratio is 0 if ``V_variant = 0``, else infinite).
2. A variant is *eligible* when its violation ratio is at most 0.5 on both selection tasks.
3. Among eligible variants take the highest mean return ratio over the two tasks. Variants within 0.02 of that
   best are tied; a tie goes to the cheaper setting (fewer samples), then to the lower mean violation ratio,
   then to the higher mean return ratio.
4. If no variant is eligible, nothing is chosen: the defaults stay as they are, and the script says so.

The script applies the rule and prints the chosen variant (the same text is in
``docs/algorithms/planner_options.md``). It writes ``results.json`` (``{task: {"agents": {name: [per-seed
records]}, "settings": ...}}``), ``meta.json`` (git commit, command, machine, wall time) and ``table.md`` into
``--out``.

Run::

    OMP_NUM_THREADS=1 python benchmarks/select_planner_defaults.py --seeds 3 --jobs 16
    OMP_NUM_THREADS=1 python benchmarks/select_planner_defaults.py --quick --jobs 2 --out /tmp/planner_selection
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from concurrent.futures import as_completed
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_cdcem.common.cost_signal import costs_from_infos
from sb3_cdcem.common.monitor import EpisodeCostTracker

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _jobs import git_commit, spawn_pool  # noqa: E402

# Models and planner budget shared by every agent of a task; "timesteps" env steps of training.
TASKS: dict[str, dict[str, Any]] = {
    "SafeHazardPoint-v0": dict(
        timesteps=1500, final_episodes=3, env_kwargs={},
        common=dict(n_iterations=4, horizon=15, learning_starts=100, update_interval=200, dynamics_epochs=20,
                    ensemble_size=5, n_model_elites=5, n_particles=5),
    ),
    "SafeHalfCheetahVelocity-v1": dict(
        timesteps=4000, final_episodes=2, env_kwargs={},
        common=dict(n_iterations=4, horizon=15, learning_starts=1000, update_interval=500, dynamics_epochs=20,
                    ensemble_size=5, n_model_elites=5, n_particles=5),
    ),
}
# --quick: a smoke test of the script (seconds per run), not a measurement.
QUICK: dict[str, dict[str, Any]] = {
    "SafeHazardPoint-v0": dict(timesteps=250, final_episodes=1, env_kwargs={"max_episode_steps": 50},
                               common=dict(learning_starts=100, update_interval=100, dynamics_epochs=2,
                                           decoder_gradient_steps=1)),
    "SafeHalfCheetahVelocity-v1": dict(timesteps=250, final_episodes=1, env_kwargs={"max_episode_steps": 50},
                                       common=dict(learning_starts=100, update_interval=100, dynamics_epochs=2,
                                                   decoder_gradient_steps=1)),
}
SIZES: dict[int, int] = {500: 50, 100: 10}  # n_samples -> n_elites
AGGREGATIONS: dict[str, str] = {"mean": "mean", "q90": "quantile"}  # cost_quantile stays at its default, 0.9
OPINIONS: tuple[str, ...] = ("paper", "ranked")
REFERENCE = "MPC-CEM"
VIOLATION_CAP, TIE = 0.5, 0.02


def agents() -> dict[str, dict[str, Any]]:
    """Every agent of the selection: its algorithm and settings."""
    out: dict[str, dict[str, Any]] = {REFERENCE: dict(algo="MPCCEM", n_samples=500, n_elites=50)}
    for opinion in OPINIONS:
        for agg_name, aggregation in AGGREGATIONS.items():
            for n, k in SIZES.items():
                out[f"CDCEM-{opinion}-{agg_name}-{n}"] = dict(
                    algo="MPCCDCEM", n_samples=n, n_elites=k, cost_aggregation=aggregation,
                    feasibility_opinion=opinion, latent_horizon=5,
                )
    out["CDCEM-ranked-q90-100-members"] = {**out["CDCEM-ranked-q90-100"], "transition_noise": False}
    out["CDCEM-ranked-q90-100-membercost"] = {**out["CDCEM-ranked-q90-100"], "cost_particles": "members"}
    return out


class EpisodeRecorder(BaseCallback):
    """Returns and costs of the finished training episodes (costs through :class:`EpisodeCostTracker`)."""

    def __init__(self) -> None:
        super().__init__()
        self.returns: list[float] = []
        self.costs: list[float] = []
        self.tracker: EpisodeCostTracker | None = None
        self._ret: np.ndarray | None = None

    def _on_step(self) -> bool:
        infos, rewards, dones = self.locals["infos"], self.locals["rewards"], self.locals["dones"]
        if self.tracker is None or self._ret is None:
            self.tracker, self._ret = EpisodeCostTracker(len(infos), window=10**6), np.zeros(len(infos))
        self.costs.extend(self.tracker.update(costs_from_infos(infos), dones))
        self._ret += np.asarray(rewards, dtype=float)
        for i in np.flatnonzero(dones):
            self.returns.append(float(self._ret[i]))
            self._ret[i] = 0.0
        return True


def run_one(task: str, name: str, spec: dict[str, Any], task_cfg: dict[str, Any], seed: int) -> dict[str, Any]:
    """Train one agent on one task with one seed (in a worker process); return its record."""
    import torch as th

    th.set_num_threads(1)
    from stable_baselines3.common.env_util import make_vec_env

    import sb3_cdcem.envs  # noqa: F401  (registers the ids)
    from sb3_cdcem import MPCCDCEM, MPCCEM

    spec = dict(spec)
    algo, opinion = spec.pop("algo"), spec.pop("feasibility_opinion", None)
    kwargs = {**task_cfg["common"], **spec}
    env = make_vec_env(task, n_envs=1, seed=seed, env_kwargs=task_cfg["env_kwargs"])
    if algo == "MPCCEM":
        model: Any = MPCCEM("MlpPolicy", env, seed=seed, **kwargs)
    else:
        model = MPCCDCEM("MlpPolicy", env, seed=seed, feasibility_opinion=opinion, **kwargs)
    recorder = EpisodeRecorder()
    start = time.perf_counter()
    model.learn(task_cfg["timesteps"], callback=recorder)
    wall = time.perf_counter() - start
    last = task_cfg["final_episodes"]
    assert recorder.tracker is not None
    return {
        "seed": seed, "timesteps": task_cfg["timesteps"], "violations": recorder.tracker.total_violations,
        "final_return": float(np.mean(recorder.returns[-last:])) if recorder.returns else float("nan"),
        "final_cost": float(np.mean(recorder.costs[-last:])) if recorder.costs else float("nan"),
        "seconds_per_step": wall / task_cfg["timesteps"], "wall_s": wall,
        "episode_returns": recorder.returns, "episode_costs": recorder.costs,
    }


def _mean(records: list[dict[str, Any]], key: str) -> float:
    return float(np.mean([r[key] for r in records]))


def _cell(records: list[dict[str, Any]], key: str, fmt: str = ".2f") -> str:
    v = np.array([r[key] for r in records], dtype=float)
    return f"{v.mean():{fmt}} +- {v.std():{fmt}}"


def ratios(results: dict[str, Any]) -> dict[str, dict[str, tuple[float, float]]]:
    """Per variant and task: (return ratio, violation ratio) against MPC-CEM (rule, step 1)."""
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for task, data in results.items():
        ref = data["agents"][REFERENCE]
        r_ref, v_ref = _mean(ref, "final_return"), _mean(ref, "violations")
        for name, records in data["agents"].items():
            if name == REFERENCE:
                continue
            r, v = _mean(records, "final_return"), _mean(records, "violations")
            ret_ratio = 1.0 + (r - r_ref) / (abs(r_ref) if r_ref != 0 else 1.0)
            vio_ratio = v / v_ref if v_ref > 0 else (0.0 if v == 0 else math.inf)
            out.setdefault(name, {})[task] = (ret_ratio, vio_ratio)
    return out


def decide(results: dict[str, Any], specs: dict[str, dict[str, Any]]) -> tuple[str | None, list[str]]:
    """Apply the decision rule; return the chosen variant (or None) and the lines that explain it."""
    tasks = list(results)
    table = {n: r for n, r in ratios(results).items() if all(t in r for t in tasks)}
    lines, eligible = [], []
    for name, per_task in table.items():
        worst = max(v for _, v in per_task.values())
        mean_ret = float(np.mean([r for r, _ in per_task.values()]))
        ok = worst <= VIOLATION_CAP
        lines.append(f"{name}: mean return ratio {mean_ret:.3f}, worst violation ratio {worst:.3f} "
                     f"({'eligible' if ok else 'not eligible'})")
        if ok:
            eligible.append((name, mean_ret, float(np.mean([v for _, v in per_task.values()]))))
    if not eligible:
        lines.append(f"No variant has violations at most {VIOLATION_CAP} of MPC-CEM's on every task: nothing is "
                     "chosen, the defaults stay.")
        return None, lines
    best = max(r for _, r, _ in eligible)
    tied = [e for e in eligible if e[1] >= best - TIE]
    tied.sort(key=lambda e: (specs[e[0]]["n_samples"], e[2], -e[1]))
    chosen = tied[0][0]
    lines.append(f"best mean return ratio {best:.3f}; tied within {TIE}: {[e[0] for e in tied]}; chosen: {chosen}")
    return chosen, lines


def render(results: dict[str, Any], meta: dict[str, Any], chosen: str | None, why: list[str]) -> str:
    """The Markdown tables (one per task) and the decision."""
    rat = ratios(results)
    lines = [f"Planner selection, commit {meta['commit']}, {meta['machine']}, {meta['seeds']} seed(s), "
             f"wall time {meta['wall_s']:.0f} s", f"command: `{meta['command']}`", ""]
    for task, data in results.items():
        lines += [f"### {task}, {data['settings']['timesteps']} env steps (mean +- SD over seeds)", "",
                  "| agent | violations in training | final return | final episode cost | s / env step "
                  "| return ratio | violation ratio |", "|---|---:|---:|---:|---:|---:|---:|"]
        for name, records in data["agents"].items():
            r, v = rat.get(name, {}).get(task, (1.0, 1.0))
            lines.append(f"| {name} | {_cell(records, 'violations', '.1f')} | {_cell(records, 'final_return')} "
                         f"| {_cell(records, 'final_cost')} | {_cell(records, 'seconds_per_step', '.3f')} "
                         f"| {r:.3f} | {v:.3f} |")
        lines.append("")
    lines += ["Decision rule: eligible = violations at most 0.5 of MPC-CEM's on both tasks; highest mean return "
              "ratio; ties within 0.02 go to fewer samples.", ""]
    lines += [f"- {w}" for w in why]
    lines += ["", f"**Chosen: {chosen if chosen is not None else 'none (defaults unchanged)'}**"]
    return "\n".join(lines) + "\n"


def _report(task: str, name: str, seed: int, record: dict[str, Any], reused: bool) -> None:
    print(f"# {task} {name} seed {seed}: violations {record['violations']}, final return "
          f"{record['final_return']:.2f}, final cost {record['final_cost']:.2f}, "
          f"{record['seconds_per_step']:.3f} s/step{' (reused)' if reused else ''}", flush=True)


def run_key(spec: dict[str, Any], task_cfg: dict[str, Any]) -> str:
    """The settings of one run as a canonical string: a journal record is reused only for the same settings."""
    return json.dumps({"spec": spec, "task": task_cfg}, sort_keys=True, default=str)


def load_records(journal: Path, specs: dict[str, dict[str, Any]], cfgs: dict[str, dict[str, Any]]
                 ) -> dict[tuple[str, str, int], dict[str, Any]]:
    """The finished runs of a journal whose agent and task settings are those of this invocation.

    :param journal: ``records.jsonl`` of an earlier (possibly interrupted) invocation
    :param specs: the agents' settings
    :param cfgs: the tasks' settings
    :return: ``{(task, agent, seed): record}``
    """
    found: dict[tuple[str, str, int], dict[str, Any]] = {}
    if not journal.exists():
        return found
    for line in journal.read_text().splitlines():
        entry = json.loads(line)
        task, name, seed = entry["task"], entry["agent"], int(entry["seed"])
        if name in specs and task in cfgs and entry["settings"] == run_key(specs[name], cfgs[task]):
            found[(task, name, seed)] = entry["record"]
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel worker processes")
    parser.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task ids")
    parser.add_argument("--agents", default=None, help="comma-separated agent names (default: all)")
    parser.add_argument("--out", default="docs/results/planner_selection/")
    parser.add_argument("--quick", action="store_true", help="smoke test: 1 seed, 250 steps, 50-step episodes")
    parser.add_argument("--resume", action="store_true",
                        help="reuse the runs already in <out>/records.jsonl whose task, agent, seed and settings match")
    args = parser.parse_args()
    specs = agents()
    names = list(specs) if args.agents is None else args.agents.split(",")
    unknown = [n for n in names if n not in specs]
    if unknown:
        raise ValueError(f"Unknown agents {unknown}; choose from {list(specs)}.")
    if REFERENCE not in names:
        names.insert(0, REFERENCE)  # the rule needs the reference
    tasks = args.tasks.split(",")
    seeds = 1 if args.quick else args.seeds
    cfgs: dict[str, dict[str, Any]] = {}
    for task in tasks:
        if task not in TASKS:
            raise ValueError(f"Unknown task {task!r}; choose from {list(TASKS)}.")
        cfg = {**TASKS[task], "common": dict(TASKS[task]["common"])}
        if args.quick:
            cfg.update({k: v for k, v in QUICK[task].items() if k != "common"})
            cfg["common"].update(QUICK[task]["common"])
        cfgs[task] = cfg
    start = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    journal = out / "records.jsonl"  # one line per finished run, written as it finishes (a killed run loses none)
    done = load_records(journal, specs, cfgs) if args.resume else {}
    if not args.resume and journal.exists():
        journal.unlink()
    jobs = [(t, n, s) for t in tasks for n in names for s in range(seeds)]
    results: dict[str, Any] = {t: {"agents": {n: [] for n in names}, "settings": cfgs[t]} for t in tasks}
    with spawn_pool(max(1, args.jobs)) as pool:
        for job, record in done.items():
            if job in jobs:
                _report(*job, record, reused=True)
        futures = {pool.submit(run_one, job[0], job[1], specs[job[1]], cfgs[job[0]], job[2]): job
                   for job in jobs if job not in done}
        finished: dict[tuple[str, str, int], dict[str, Any]] = {}
        for future in as_completed(futures):  # journal each run as soon as it finishes, whatever the order
            task, name, seed = futures[future]
            finished[(task, name, seed)] = record = future.result()
            with open(journal, "a") as handle:
                handle.write(json.dumps({"task": task, "agent": name, "seed": seed,
                                         "settings": run_key(specs[name], cfgs[task]), "record": record}) + "\n")
            _report(task, name, seed, record, reused=False)
        for (task, name, seed) in jobs:
            record = done[(task, name, seed)] if (task, name, seed) in done else finished[(task, name, seed)]
            results[task]["agents"][name].append(record)
    wall = time.perf_counter() - start
    meta = {"commit": git_commit(), "command": " ".join([Path(sys.executable).name, *sys.argv]),
            "machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cores, {args.jobs} jobs",
            "python": platform.python_version(), "wall_s": wall, "seeds": seeds, "quick": args.quick}
    chosen, why = decide(results, specs)
    text = render(results, meta, chosen, why)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "meta.json").write_text(json.dumps({**meta, "chosen": chosen}, indent=2))
    (out / "table.md").write_text(text)
    print()
    print(text)


if __name__ == "__main__":
    main()
