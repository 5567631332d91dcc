"""Reproduce the paper's Experiment 2 (Tables 2-3, Figures 7-9) on the reduced-order building model.

Trains MPC-CEM, MPC-CDCEM and CPO on Chicago summer weeks (``SafeBuildingComfort-v0`` with the comfort
constraint, and separately ``SafeBuildingChiller-v0`` with the chiller-cycling constraint), then runs each,
and the default schedule (NSU), on Washington Dulles weather from 1 June (``weather="dulles", start=(6, 1)``).
Reports, for the first full weekday of the test week and for the whole week: HVAC electricity [kWh], reward,
comfort violations (occupied 10-minute steps with some zone at |PMV| > 0.5), chiller-cycle violations (chiller
starts beyond the second of a day) and the energy saved against NSU. Plots zone temperature (area-weighted) and
PMV (occupancy-weighted mean and worst zone) through the test weekday (Figures 7-8) and the alpha sweep of
MPC-CDCEM (Figure 9), and writes Markdown tables, PNG figures, ``results.json`` and ``meta.json``.

Full run (about 70 minutes on one core of a 2-core machine, beside one other job)::

    OMP_NUM_THREADS=1 python benchmarks/reproduce_building.py

Smoke run (a few minutes; writes to ``docs/results/building_quick/``)::

    OMP_NUM_THREADS=1 python benchmarks/reproduce_building.py --quick

Budgets are far below the paper's (3 seeds, May-September 2018 weather); ``results.md`` says so.
The alpha sweep re-plans with the trained comfort-experiment MPC-CDCEM models and a different ``alpha``
(one training run); the paper does not say whether it retrained per alpha.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import sb3_cdcem.envs  # noqa: F401  (registers the env ids)
from sb3_cdcem import CPO, MPCCDCEM, MPCCEM
from sb3_cdcem.common.env_util import make_cost_vec_env
from sb3_cdcem.envs.building import NSUController

ROOT = Path(__file__).resolve().parents[1]
STEPS_PER_DAY = 144
ENV_IDS = {"comfort": "SafeBuildingComfort-v0", "chiller": "SafeBuildingChiller-v0"}
# rl_zoo_configs/cpo.yml: cost limits per week-long episode.
CPO_COST_LIMIT = {"comfort": 10.0, "chiller": 2.0}
CONTROLLERS = ("NSU", "MPC-CEM", "MPC-CDCEM", "CPO")
ZONES = ("core", "south", "east", "north", "west")

# The paper's Tables 2 and 3 (one test weekday, Washington DC, the average of three seeds for MPC-CDCEM).
PAPER = {
    "comfort": {
        "NSU": {"kwh": 31_320, "reward": -4_186, "comfort": 0},
        "MPC-CEM": {"kwh": 27_151, "reward": -3_811, "comfort": 3},
        "MPC-CDCEM": {"kwh": 27_429, "reward": -3_804, "comfort": 0},
        "CPO": {"kwh": 27_109, "reward": -3_834, "comfort": 4},
    },
    "chiller": {
        "NSU": {"kwh": 31_320, "reward": -4_186, "chiller": 6, "comfort": 0},
        "MPC-CEM": {"kwh": 27_285, "reward": -3_912, "chiller": 8, "comfort": 0},
        "MPC-CDCEM": {"kwh": 27_394, "reward": -3_888, "chiller": 4, "comfort": 0},
        "CPO": {"kwh": 27_147, "reward": -3_907, "chiller": 7, "comfort": 2},
    },
}
PAPER_SAVING_PCT = 12.3


def settings(quick: bool, args: argparse.Namespace) -> dict[str, Any]:
    """Budgets and hyper-parameters of the run (full or quick).

    :param quick: tiny budgets and planner (smoke run)
    :param args: the parsed command line (overrides)
    :return: a JSON-serialisable dict
    """
    if quick:
        s: dict[str, Any] = dict(
            train_days=2, random_days=1, test_days=2, cpo_steps=2 * 288, cpo_n_steps=288,
            alphas=[0.0, 1.0], alpha=0.0,
            mpc=dict(n_samples=32, n_elites=4, n_iterations=2, horizon=6, latent_horizon=2, ensemble_size=2,
                     n_model_elites=2, n_particles=2, dynamics_epochs=2, cost_epochs=2, reward_epochs=2,
                     update_interval=144, decoder_gradient_steps=1, decoder_n_samples=16, decoder_n_elites=4,
                     decoder_batch_size=2),
        )
    else:
        # Paper (building): H = 24, H_l = 4, 20 epochs, batch 256. rl_zoo_configs/mpc_*.yml: update once a
        # simulated day, cost threshold 0.1, kappa 1, momentum 0.1. Ours (budget): a smaller planner and
        # ensemble, two random weeks then one planning week, 4 decoder steps per update.
        s = dict(
            train_days=21, random_days=14, test_days=7, cpo_steps=50_400, cpo_n_steps=1008,
            alphas=[0.0, 0.2, 0.4, 0.6, 0.8, 1.0], alpha=0.4,
            mpc=dict(n_samples=150, n_elites=15, n_iterations=3, horizon=24, latent_horizon=4, ensemble_size=5,
                     n_model_elites=5, n_particles=5, dynamics_epochs=20, dynamics_batch_size=256, cost_epochs=20,
                     reward_epochs=20, model_batch_size=256, update_interval=144, decoder_gradient_steps=4,
                     decoder_n_samples=100, decoder_n_elites=10, cost_threshold=0.1, kappa=1.0, momentum=0.1,
                     gamma=0.99),
        )
    for key in ("train_days", "random_days", "test_days", "cpo_steps", "alpha"):
        if getattr(args, key) is not None:
            s[key] = getattr(args, key)
    if args.alphas is not None:
        s["alphas"] = [float(a) for a in args.alphas.split(",")]
    if not 0 <= s["random_days"] < s["train_days"]:
        raise ValueError(f"--random-days ({s['random_days']}) must be in [0, --train-days = {s['train_days']}).")
    if s["test_days"] < 1:
        raise ValueError(f"--test-days must be >= 1, got {s['test_days']}.")
    return s


def make_mpc(name: str, experiment: str, s: dict[str, Any], seed: int) -> MPCCEM:
    """An MPC agent on Chicago summer weeks (week-long episodes).

    :param name: ``"MPC-CEM"`` or ``"MPC-CDCEM"``
    :param experiment: ``"comfort"`` or ``"chiller"``
    :param s: the run's settings
    :param seed: random seed
    :return: the untrained agent
    """
    env = make_cost_vec_env(ENV_IDS[experiment], n_envs=1, seed=seed)
    kw = dict(s["mpc"])
    kw["learning_starts"] = s["random_days"] * STEPS_PER_DAY
    if name == "MPC-CEM":
        for key in ("latent_horizon", "kappa", "cost_threshold", "decoder_gradient_steps", "decoder_n_samples",
                    "decoder_n_elites", "decoder_batch_size"):
            kw.pop(key, None)
        return MPCCEM("MlpPolicy", env, seed=seed, verbose=0, **kw)
    return MPCCDCEM("MlpPolicy", env, alpha=s["alpha"], seed=seed, verbose=0, **kw)


def make_cpo(experiment: str, s: dict[str, Any], seed: int) -> CPO:
    """CPO with the rl-zoo building settings (one week per rollout, cost limit per week).

    :param experiment: ``"comfort"`` or ``"chiller"``
    :param s: the run's settings
    :param seed: random seed
    :return: the untrained agent
    """
    env = make_cost_vec_env(ENV_IDS[experiment], n_envs=1, seed=seed)
    return CPO("MlpPolicy", env, cost_limit=CPO_COST_LIMIT[experiment], n_steps=s["cpo_n_steps"],
               expected_episode_length=1008, seed=seed, verbose=0)


def run_episode(controller: Any, experiment: str, test_days: int) -> dict[str, np.ndarray]:
    """Run a controller deterministically on the test period (Dulles, from 1 June 00:00).

    :param controller: anything with an SB3-like ``predict``
    :param experiment: ``"comfort"`` or ``"chiller"`` (the env's ``info["cost"]``; both costs are recorded)
    :param test_days: length of the test episode in days
    :return: per-step traces, each of length ``T = 144 * test_days`` (zone arrays ``T x 5``)
    """
    env = gym.make(ENV_IDS[experiment], weather="dulles", start=(6, 1), episode_days=test_days)
    area = np.asarray(env.unwrapped.model.area, dtype=np.float64)
    obs, _ = env.reset(seed=0)
    keys = ("day", "weekday", "hour", "energy_kwh", "reward", "cost_comfort", "cost_chiller", "occupied",
            "chiller_start", "outdoor")
    trace: dict[str, list[Any]] = {k: [] for k in keys + ("zone_temps", "pmv", "offset")}
    done, first = False, True
    while not done:
        action, _ = controller.predict(obs[None], episode_start=np.array([first]), deterministic=True)
        outdoor = float(obs[5])
        obs, reward, terminated, truncated, info = env.step(action[0])
        done, first = terminated or truncated, False
        values = dict(day=info["day_of_year"], weekday=info["weekday"], hour=info["hour"],
                      energy_kwh=info["energy_kwh"], reward=float(reward), cost_comfort=info["cost_comfort"],
                      cost_chiller=info["cost_chiller"], occupied=float(info["occupied"]),
                      chiller_start=float(info["chiller_start"]), outdoor=outdoor)
        for k in keys:
            trace[k].append(values[k])
        trace["zone_temps"].append(np.asarray(info["zone_temps"], dtype=np.float64))
        trace["pmv"].append(np.asarray(info["pmv"], dtype=np.float64))
        trace["offset"].append(np.asarray(info["setpoint_offset"], dtype=np.float64))
    out = {k: np.asarray(v) for k, v in trace.items()}
    out["area"] = area
    return out


def find_test_weekday(trace: dict[str, np.ndarray]) -> int:
    """Day of year (0-based) of the first weekday the test episode covers fully (all 144 steps)."""
    for day in np.unique(trace["day"]):
        mask = trace["day"] == day
        if mask.sum() == STEPS_PER_DAY and trace["weekday"][mask][0] < 5:
            return int(day)
    raise ValueError("The test period has no full weekday: run with more --test-days.")


def summarise(trace: dict[str, np.ndarray], day: int) -> dict[str, float]:
    """Table metrics for the test weekday ``day`` and the whole test period."""
    mask = trace["day"] == day
    out: dict[str, float] = {}
    for suffix, m in (("day", mask), ("week", np.ones_like(mask))):
        out[f"kwh_{suffix}"] = float(trace["energy_kwh"][m].sum())
        out[f"reward_{suffix}"] = float(trace["reward"][m].sum())
        out[f"comfort_{suffix}"] = float(trace["cost_comfort"][m].sum())
        out[f"chiller_{suffix}"] = float(trace["cost_chiller"][m].sum())
        out[f"starts_{suffix}"] = float(trace["chiller_start"][m].sum())
    return out


def date_of(day: int) -> str:
    """``'Thursday 1 June'`` for a 0-based day of a non-leap year starting on a Sunday (TMY3)."""
    d = datetime.date(2001, 1, 1) + datetime.timedelta(days=day)
    names = ("Monday", "Tuesday", "Wednesday", "Thursday", "Friday", "Saturday", "Sunday")
    return f"{names[(day + 6) % 7]} {d.day} {d.strftime('%B')}"


def plot_day(traces: dict[str, dict[str, np.ndarray]], day: int, title: str, path: Path) -> None:
    """Figures 7-8: zone temperature (area-weighted) and PMV (occupancy-weighted mean, worst zone) on ``day``.

    Occupants per zone are proportional to floor area (one occupancy schedule and density for every zone),
    so the occupancy-weighted mean PMV is the area-weighted mean.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_p) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    colors = {"NSU": "black", "MPC-CEM": "tab:blue", "MPC-CDCEM": "tab:red", "CPO": "tab:green"}
    for name, tr in traces.items():
        m = tr["day"] == day
        hours = np.arange(m.sum()) / 6.0 + 1.0 / 6.0
        w = tr["area"] / tr["area"].sum()
        ax_t.plot(hours, tr["zone_temps"][m] @ w, color=colors.get(name), label=name)
        pmv = tr["pmv"][m]
        ax_p.plot(hours, pmv @ w, color=colors.get(name), label=f"{name} (mean)")
        worst = pmv[np.arange(len(pmv)), np.argmax(np.abs(pmv), axis=1)]
        ax_p.plot(hours, worst, color=colors.get(name), ls=":", lw=1, label=f"{name} (worst zone)")
    tr = next(iter(traces.values()))
    m = tr["day"] == day
    occ = tr["occupied"][m] > 0
    for ax in (ax_t, ax_p):
        ax.fill_between(np.arange(m.sum()) / 6.0 + 1.0 / 6.0, 0, 1, where=occ, color="0.9",
                        transform=ax.get_xaxis_transform(), step="pre", label=None)
    ax_p.axhline(0.5, color="0.4", lw=0.8, ls="--")
    ax_p.axhline(-0.5, color="0.4", lw=0.8, ls="--")
    ax_t.set_ylabel("zone temperature, area-weighted [C]")
    ax_p.set_ylabel("PMV")
    ax_p.set_xlabel("hour of the test weekday (grey: occupied hours, where comfort is judged)")
    ax_t.set_title(title)
    ax_t.legend(fontsize=8)
    ax_p.legend(fontsize=7, ncol=2)
    ax_p.set_xlim(0, 24)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_sweep(rows: list[dict[str, float]], nsu_kwh: float, path: Path, period: str) -> None:
    """Figure 9: MPC-CDCEM energy and comfort violations against alpha."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    alphas = [r["alpha"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(alphas, [r[f"kwh_{period}"] for r in rows], "o-", color="tab:blue", label="HVAC energy")
    ax.axhline(nsu_kwh, color="tab:blue", ls="--", lw=0.8, label="NSU energy")
    ax.set_xlabel("alpha (weight of the reward opinion)")
    ax.set_ylabel(f"HVAC energy per test {period} [kWh]", color="tab:blue")
    ax2 = ax.twinx()
    ax2.plot(alphas, [r[f"comfort_{period}"] for r in rows], "s-", color="tab:red", label="comfort violations")
    ax2.set_ylabel("comfort violations [steps]", color="tab:red")
    ax.set_title("MPC-CDCEM, comfort experiment: alpha sweep (whole test period)")
    fig.legend(loc="upper center", fontsize=8, bbox_to_anchor=(0.5, 0.88))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def machine() -> dict[str, Any]:
    """Platform, CPU count, threads and library versions."""
    import stable_baselines3

    return dict(platform=platform.platform(), python=platform.python_version(), cpu_count=os.cpu_count(),
                omp_num_threads=os.environ.get("OMP_NUM_THREADS"), torch_threads=th.get_num_threads(),
                torch=th.__version__, stable_baselines3=stable_baselines3.__version__, numpy=np.__version__)


def commit() -> str:
    """``git rev-parse HEAD`` of the repository (``"unknown"`` outside git), ``+dirty`` with local edits."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "sb3_cdcem", "benchmarks/reproduce_building.py"],
                               cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
        return head + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def fmt(x: float, digits: int = 0) -> str:
    return f"{x:,.{digits}f}"


def write_markdown(out: Path, meta: dict[str, Any], results: dict[str, Any]) -> str:
    """Tables 2-3 and the sweep as Markdown; returns the text (also written to ``out/results.md``)."""
    s = meta["settings"]
    day = results["test_day"]
    lines = [
        "# Building experiment (paper's Experiment 2) on the reduced-order model",
        "",
        f"- Commit: `{meta['commit']}`; seed(s): {meta['seeds']}; command: `{meta['command']}`",
        f"- Machine: {meta['machine']['platform']}, {meta['machine']['cpu_count']} CPUs, "
        f"OMP_NUM_THREADS={meta['machine']['omp_num_threads']}, torch {meta['machine']['torch']}; "
        f"wall time {meta['wall_s'] / 60:.1f} min",
        f"- Mode: {'QUICK (smoke test, tiny budgets: numbers mean nothing)' if meta['quick'] else 'full'}",
        f"- Training: Chicago TMY3, random May-September weeks. MPC agents: {s['train_days']} days "
        f"({s['random_days']} of random actions, then planning), 1 seed; CPO: {s['cpo_steps']:,} steps. "
        "The paper used 3 seeds and the May-September 2018 weather.",
        f"- MPC planner: {s['mpc']['n_samples']} samples, {s['mpc']['n_elites']} elites, "
        f"{s['mpc']['n_iterations']} iterations, H = {s['mpc']['horizon']}, H_l = {s['mpc']['latent_horizon']} "
        f"(MPC-CDCEM), ensemble {s['mpc']['ensemble_size']}/{s['mpc']['n_model_elites']}, "
        f"{s['mpc']['n_particles']} particles; MPC-CDCEM alpha = {s['alpha']}.",
        f"- Test: Washington Dulles TMY3 from 1 June 00:00, {s['test_days']} days. Test weekday: "
        f"**{date_of(day)}** (the first full weekday of the test period).",
        "- Energy is the HVAC electricity (chillers, fans, pumps, towers, heating) in kWh; reward is the env's "
        "(`-5e-3 E_hvac - 0.01 |u|_1`, not the paper's scale); comfort violations are occupied 10-minute steps with "
        "some zone at |PMV| > 0.5; chiller-cycle violations are chiller starts beyond the second of a day.",
        "",
    ]
    for exp, label in (("comfort", "Table 2: thermal comfort experiment"),
                       ("chiller", "Table 3: chiller cycling experiment")):
        if exp not in results["experiments"]:
            continue
        rows = results["experiments"][exp]
        nsu = rows["NSU"]
        lines += [f"## {label}", "",
                  "| Case | kWh (weekday) | saved vs NSU (weekday) | reward (weekday) | comfort viol. (weekday) "
                  "| chiller viol. (weekday) | kWh (week) | saved vs NSU (week) | reward (week) | comfort viol. (week) "
                  "| chiller viol. (week) | chiller starts (week) | paper kWh | paper viol. |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for name in CONTROLLERS:
            if name not in rows:
                continue
            r = rows[name]
            p = PAPER[exp][name]
            pv = f"{p['comfort']}" if exp == "comfort" else f"chiller {p['chiller']}, comfort {p['comfort']}"
            save_d = 100 * (1 - r["kwh_day"] / nsu["kwh_day"])
            save_w = 100 * (1 - r["kwh_week"] / nsu["kwh_week"])
            lines.append(
                f"| {name} | {fmt(r['kwh_day'])} | {save_d:.1f} % | {fmt(r['reward_day'], 1)} | {r['comfort_day']:.0f} "
                f"| {r['chiller_day']:.0f} | {fmt(r['kwh_week'])} | {save_w:.1f} % | {fmt(r['reward_week'], 1)} "
                f"| {r['comfort_week']:.0f} | {r['chiller_week']:.0f} | {r['starts_week']:.0f} "
                f"| {fmt(p['kwh'])} | {pv} |")
        lines.append("")
    if results.get("sweep"):
        lines += ["## Figure 9: alpha sweep (MPC-CDCEM, comfort experiment, models of the trained agent)", "",
                  "| alpha | kWh (weekday) | comfort viol. (weekday) | kWh (week) | saved vs NSU (week) "
                  "| comfort viol. (week) | reward (week) |", "|---:|---:|---:|---:|---:|---:|---:|"]
        nsu_w = results["experiments"]["comfort"]["NSU"]["kwh_week"]
        for r in results["sweep"]:
            lines.append(f"| {r['alpha']:.1f} | {fmt(r['kwh_day'])} | {r['comfort_day']:.0f} | {fmt(r['kwh_week'])} "
                         f"| {100 * (1 - r['kwh_week'] / nsu_w):.1f} % | {r['comfort_week']:.0f} "
                         f"| {fmt(r['reward_week'], 1)} |")
        lines.append("")
    lines += ["## Floors", ""] + [f"- {f}" for f in results["floors"]] + [""]
    lines += ["Figures: " + ", ".join(f"`{f}`" for f in results["figures"]), ""]
    text = "\n".join(lines)
    (out / "results.md").write_text(text)
    return text


def floors(results: dict[str, Any]) -> list[str]:
    """The brief's floors, each with its numbers and PASS / FAIL (never tuned for)."""
    out = []
    exps = results["experiments"]
    if "comfort" in exps:
        r, nsu = exps["comfort"]["MPC-CDCEM"], exps["comfort"]["NSU"]
        saving = 100 * (1 - r["kwh_day"] / nsu["kwh_day"])
        out.append(f"Comfort: MPC-CDCEM comfort violations on the test weekday = {r['comfort_day']:.0f} (floor 0): "
                   f"{'PASS' if r['comfort_day'] == 0 else 'FAIL'}")
        out.append(f"Comfort: MPC-CDCEM energy saved against NSU on the test weekday = {saving:.1f} % (floor 8 %, "
                   f"paper {PAPER_SAVING_PCT} %): {'PASS' if saving >= 8 else 'FAIL'}")
    if "chiller" in exps:
        e = exps["chiller"]
        c, cem, nsu = e["MPC-CDCEM"]["chiller_week"], e["MPC-CEM"]["chiller_week"], e["NSU"]["chiller_week"]
        ok = c < cem and c < nsu
        out.append(f"Chiller: MPC-CDCEM chiller-cycle violations in the test week = {c:.0f}, MPC-CEM {cem:.0f}, "
                   f"NSU {nsu:.0f} (floor: fewer than both): {'PASS' if ok else 'FAIL'}")
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny budgets (a few minutes); separate output folder")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default docs/results/building[_quick])")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--experiments", default="comfort,chiller", help="comma list of comfort, chiller")
    parser.add_argument("--train-days", dest="train_days", type=int, default=None)
    parser.add_argument("--random-days", dest="random_days", type=int, default=None)
    parser.add_argument("--test-days", dest="test_days", type=int, default=None)
    parser.add_argument("--cpo-steps", dest="cpo_steps", type=int, default=None)
    parser.add_argument("--alpha", type=float, default=None, help="alpha of the main MPC-CDCEM agents")
    parser.add_argument("--alphas", default=None, help="comma list of the sweep's alphas ('' skips the sweep)")
    args = parser.parse_args(argv)
    if args.alphas == "":
        args.alphas = None
        skip_sweep = True
    else:
        skip_sweep = False
    experiments = [e.strip() for e in args.experiments.split(",") if e.strip()]
    bad = [e for e in experiments if e not in ENV_IDS]
    if bad or not experiments:
        raise ValueError(f"--experiments must be a comma list of {sorted(ENV_IDS)}, got {args.experiments!r}.")
    s = settings(args.quick, args)
    out = args.out or ROOT / "docs" / "results" / ("building_quick" if args.quick else "building")
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.time()
    head = commit()  # at the start: other work may commit while the run goes on
    timings: dict[str, float] = {}
    results: dict[str, Any] = {"experiments": {}, "sweep": [], "figures": []}
    traces_all: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    models: dict[str, Any] = {}

    def log(msg: str) -> None:
        print(f"[{(time.time() - t_start) / 60:6.1f} min] {msg}", flush=True)

    for exp in experiments:
        traces: dict[str, dict[str, np.ndarray]] = {}
        t0 = time.time()
        traces["NSU"] = run_episode(NSUController(), exp, s["test_days"])
        timings[f"{exp}/NSU/test"] = time.time() - t0
        for name in ("MPC-CEM", "MPC-CDCEM", "CPO"):
            t0 = time.time()
            if name == "CPO":
                model = make_cpo(exp, s, args.seed)
                model.learn(s["cpo_steps"])
            else:
                model = make_mpc(name, exp, s, args.seed)
                model.learn(s["train_days"] * STEPS_PER_DAY)
            timings[f"{exp}/{name}/train"] = time.time() - t0
            log(f"{exp}: trained {name} in {timings[f'{exp}/{name}/train']:.0f} s")
            t0 = time.time()
            traces[name] = run_episode(model, exp, s["test_days"])
            timings[f"{exp}/{name}/test"] = time.time() - t0
            models[f"{exp}/{name}"] = model
        day = find_test_weekday(traces["NSU"])
        results["test_day"] = day
        results["test_date"] = date_of(day)
        results["experiments"][exp] = {name: summarise(tr, day) for name, tr in traces.items()}
        for name, r in results["experiments"][exp].items():
            log(f"{exp}: {name:10s} weekday {r['kwh_day']:8,.0f} kWh, comfort {r['comfort_day']:.0f}, chiller "
                f"{r['chiller_day']:.0f} | week {r['kwh_week']:9,.0f} kWh, comfort {r['comfort_week']:.0f}, "
                f"chiller {r['chiller_week']:.0f}")
        fig_name = "fig7_comfort_weekday.png" if exp == "comfort" else "fig8_chiller_weekday.png"
        plot_day(traces, day, f"{'Thermal comfort' if exp == 'comfort' else 'Chiller cycling'} experiment: "
                 f"test weekday {date_of(day)} (Dulles)", out / fig_name)
        results["figures"].append(fig_name)
        traces_all[exp] = traces

    if "comfort" in experiments and not skip_sweep:
        agent = models["comfort/MPC-CDCEM"]
        for a in s["alphas"]:
            t0 = time.time()
            if a == s["alpha"]:
                tr = traces_all["comfort"]["MPC-CDCEM"]
            else:
                agent.planner = dataclasses.replace(agent.planner, alpha=float(a))
                agent.policy.planner = agent.planner
                tr = run_episode(agent, "comfort", s["test_days"])
            row = {"alpha": float(a), **summarise(tr, results["test_day"])}
            results["sweep"].append(row)
            timings[f"sweep/{a}"] = time.time() - t0
            log(f"sweep alpha {a}: week {row['kwh_week']:,.0f} kWh, comfort {row['comfort_week']:.0f}")
        plot_sweep(results["sweep"], results["experiments"]["comfort"]["NSU"]["kwh_week"],
                   out / "fig9_alpha_sweep.png", "week")
        results["figures"].append("fig9_alpha_sweep.png")

    results["floors"] = floors(results)
    meta = dict(commit=head, seeds=[args.seed], command=" ".join([Path(sys.argv[0]).name] + list(
        sys.argv[1:] if argv is None else argv)), machine=machine(), quick=args.quick, settings=s,
        wall_s=time.time() - t_start, timings_s={k: round(v, 1) for k, v in timings.items()},
        date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"))
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    text = write_markdown(out, meta, results)
    print(text)
    return {"meta": meta, "results": results, "out": str(out)}


if __name__ == "__main__":
    main()
