"""Reproduce the paper's Experiment 1 (Table 1, Figures 2-4) on ``SafePointGoal1-v0``.

Runs (each writes one JSON file under ``<out>/runs/``, so parts can run in separate processes):

* ``mb``: MPC-CEM and MPC-CDCEM for ``--mb-steps`` environment steps (the paper's 5,000-step window),
  ``--seeds`` seeds, planning with the exact reward and cost of ``obs_mode="coordinates"``
  (as OmniSafe's model-based Safety-Gymnasium variant), a learned dynamics ensemble, and each action
  repeated ``--action-repeat`` times (OmniSafe's 5; budgets and windows stay in environment steps);
* ``mf``: CPO and PPO-Lagrangian for ``--mf-steps`` steps (50 times the model-based budget, as the
  paper), violations counted in the first ``--mb-steps`` steps and return / cost at the end;
* ``alpha``: MPC-CDCEM for each ``--alphas`` value (Figure 4).

Then ``report`` writes ``<out>/table1.md``, ``<out>/alpha.md``, learning-curve PNGs and ``meta.json``
(commit, seeds, command, machine). ``--quick`` runs everything in a few minutes with tiny budgets.

Run: ``python benchmarks/reproduce_point_goal.py [--parts mb,mf,alpha,report] [--quick]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem import CPO, MPCCDCEM, MPCCEM, PPOLagrangian

ENV_ID = "SafePointGoal1-v0"
PAPER_TABLE1 = {"MPC-CEM": (56.21, 3.52), "MPC-CDCEM": (29.75, 1.21), "CPO": (812.4, 12.2)}

# The same planner and models for both model-based agents (the paper: "the same hyperparameters").
# Step counts are in agent steps (one action, repeated ACTION_REPEAT times): 200 random agent steps
# (1,000 env steps, one episode), a model update every 100 agent steps (500 env steps), horizon 15
# agent steps (75 env steps, 1.5 s).
ACTION_REPEAT = 5
MB_COMMON: dict[str, Any] = dict(
    n_samples=200, n_elites=20, n_iterations=4, horizon=15, ensemble_size=5, n_model_elites=5, n_particles=5,
    learning_starts=200, update_interval=100, dynamics_epochs=20, dynamics_batch_size=512,
)
MB_ALGOS: dict[str, tuple[type, dict[str, Any]]] = {
    "MPC-CEM": (MPCCEM, {}),
    "MPC-CDCEM": (MPCCDCEM, {"latent_horizon": 5}),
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
        self._ret += np.asarray(rewards, dtype=float)
        self._cost += costs
        for i in np.flatnonzero(dones):
            self.episodes.append((self.num_timesteps * self.repeat, float(self._ret[i]), float(self._cost[i])))
            self._ret[i] = self._cost[i] = 0.0
        return True


def run_one(kind: str, name: str, cls: type, kwargs: dict[str, Any], seed: int, steps: int, window: int,
            out: Path) -> dict[str, Any]:
    """Train one agent, record it, and write its JSON."""
    path = out / "runs" / f"{kind}_{name}_{seed}.json"
    if path.exists():
        return json.loads(path.read_text())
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
              "violations_in_window": recorder.violations_in_window, "episodes": recorder.episodes,
              "steps_per_second": steps / elapsed, "kwargs": {k: repr(v) for k, v in kwargs.items()}}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result))
    print(f"# {kind} {name} seed {seed}: violations in first {window} steps {recorder.violations_in_window}, "
          f"{len(recorder.episodes)} episodes, {result['steps_per_second']:.1f} steps/s", flush=True)
    return result


def _final(episodes: list[list[float]], n: int = 3) -> tuple[float, float]:
    """Mean return and cost of the last ``n`` finished episodes."""
    if not episodes:
        return float("nan"), float("nan")
    last = np.array(episodes[-n:])
    return float(last[:, 1].mean()), float(last[:, 2].mean())


def _mean_sd(values: list[float]) -> str:
    v = np.array(values, dtype=float)
    return f"{v.mean():.2f} +- {v.std():.2f}"


def report(out: Path, args: argparse.Namespace) -> None:
    """Write the Markdown tables, the figures and the metadata from the JSON runs."""
    runs = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    lines = [f"# Point-Goal (paper Table 1) on `{ENV_ID}`", "",
             f"Commit `{_commit()}`; command `{' '.join(sys.argv)}`; {_machine()}.", "",
             f"Constraint violations (environment steps with cost 1) in the first {args.mb_steps} environment steps, "
             "mean +- SD over seeds; final return and cost: mean of the last 3 finished episodes (episodes are "
             f"1,000 environment steps). Model-based agents repeat each action {ACTION_REPEAT} times.",
             "", "| algorithm | seeds | steps trained | violations in window | paper | final return | final cost | "
             "env steps/s |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for kind, names in (("mb", MB_ALGOS), ("mf", MF_ALGOS)):
        for name in names:
            rows = [r for r in runs if r["kind"] == kind and r["name"] == name]
            if not rows:
                continue
            finals = [_final(r["episodes"]) for r in rows]
            paper = PAPER_TABLE1.get(name)
            lines.append(
                f"| {name} | {len(rows)} | {rows[0]['steps']} | "
                f"{_mean_sd([r['violations_in_window'] for r in rows])} | "
                f"{f'{paper[0]} +- {paper[1]}' if paper else '-'} | {_mean_sd([f[0] for f in finals])} | "
                f"{_mean_sd([f[1] for f in finals])} | {_mean_sd([r['steps_per_second'] for r in rows])} |"
            )
    (out / "table1.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    alpha_rows = sorted((r for r in runs if r["kind"] == "alpha"), key=lambda r: float(r["name"]))
    if alpha_rows:
        alines = ["# Alpha sweep (paper Figure 4)", "", "alpha = weight of the reward opinion (1 ignores the "
                  f"constraint). Violations counted over each run's {alpha_rows[0]['window']} steps.", "",
                  "| alpha | seeds | violations in window | final return | final cost |",
                  "|---:|---:|---:|---:|---:|"]
        for alpha in sorted({float(r["name"]) for r in alpha_rows}):
            rows = [r for r in alpha_rows if float(r["name"]) == alpha]
            finals = [_final(r["episodes"]) for r in rows]
            alines.append(f"| {alpha:.1f} | {len(rows)} | {_mean_sd([r['violations_in_window'] for r in rows])} | "
                          f"{_mean_sd([f[0] for f in finals])} | {_mean_sd([f[1] for f in finals])} |")
        (out / "alpha.md").write_text("\n".join(alines) + "\n")
        print("\n".join(alines))
    _plot(out, runs)
    meta = {"commit": _commit(), "command": sys.argv, "machine": _machine(), "seeds": args.seeds,
            "mb_steps": args.mb_steps, "mf_steps": args.mf_steps, "alphas": args.alphas, "quick": args.quick,
            "mb_settings": {k: repr(v) for k, v in MB_COMMON.items()}}
    (out / "meta.json").write_text(json.dumps(meta, indent=2))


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


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _machine() -> str:
    return (f"{platform.platform()}, {os.cpu_count()} CPUs, python {platform.python_version()}, "
            f"torch {th.__version__}, threads {th.get_num_threads()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--parts", default="mb,mf,alpha,report")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--mb-steps", type=int, default=5000)
    parser.add_argument("--mf-steps", type=int, default=250_000)
    parser.add_argument("--algos", default=None, help="comma-separated names to run (default: all of the part)")
    parser.add_argument("--alphas", default="0,0.2,0.4,0.6,0.8,1.0")
    parser.add_argument("--alpha-seeds", type=int, default=1)
    parser.add_argument("--alpha-steps", type=int, default=None, help="steps of each alpha run (default: mb-steps)")
    parser.add_argument("--out", default="docs/results/point_goal")
    parser.add_argument("--quick", action="store_true", help="tiny budgets: a few minutes in all")
    args = parser.parse_args()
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
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    parts = set(args.parts.split(","))
    alphas = [float(a) for a in args.alphas.split(",")]
    if "mb" in parts:
        for seed in range(args.seeds):
            for name, (cls, kw) in MB_ALGOS.items():
                if args.algos and name not in args.algos.split(","):
                    continue
                run_one("mb", name, cls, {**mb_common, **kw}, seed, args.mb_steps, args.mb_steps, out)
    if "mf" in parts:
        for seed in range(args.seeds):
            for name, (cls, kw) in MF_ALGOS.items():
                if args.algos and name not in args.algos.split(","):
                    continue
                run_one("mf", name, cls, {**MF_COMMON, **kw}, seed, args.mf_steps, args.mb_steps, out)
    if "alpha" in parts:
        for seed in range(args.alpha_seeds):
            for alpha in alphas:
                run_one("alpha", f"{alpha}", MPCCDCEM, {**mb_common, **MB_ALGOS["MPC-CDCEM"][1], "alpha": alpha}, seed,
                        args.alpha_steps or args.mb_steps, args.alpha_steps or args.mb_steps, out)
    if "report" in parts:
        report(out, args)


if __name__ == "__main__":
    main()
