"""Reproduce the paper's Experiment 2 (Tables 2-3, Figures 7-9) on the reduced-order building model.

Agents: NSU (the default schedule), MPC-CEM, MPC-CDCEM (the class defaults of ``MPCCDCEM``'s feasibility settings),
MPC-CDCEM-paper (the paper's opinion pool pinned: ``feasibility_opinion="paper"``, ``cost_aggregation="mean"``) and
CPO, in the comfort experiment (``SafeBuildingComfort-v0``) and the chiller-cycling experiment
(``SafeBuildingChiller-v0``), ``--seeds`` seeds each.

Training (Chicago TMY3):

* **Seed data**: before planning, each MPC agent's replay buffer gets ``--seed-days`` days (default 153, the paper's
  five months: 1 May to 30 September, about 22,000 steps), walked week by week in order from 1 May (each week one
  episode started with ``reset(options={"start": (month, day)})``, the last one shorter), with ``--seed-policy``
  actions: ``nsu-noise`` (default: NSU's action plus Gaussian noise of SD ``NSU_NOISE_SD`` = 1.5 K per zone, each
  draw held for ``NSU_NOISE_HOLD`` = 6 steps (1 h), clipped to the +-3 K offsets) or ``random`` (uniform actions
  every step, as ``learning_starts`` would). Why the default: the planner holds its set-points over its 4-hour
  horizon anywhere in +-3 K; noise held for an hour shows the models the zones' and the mass's response to such
  offsets around the schedule the building is run on, where uniform per-step noise averages out in the mass.
  The seed data is logged data for the agent: it is stored with ``MPCCEM.add_transitions`` (the env's
  ``info["cost"]``, each episode's last step a time-limit truncation), and the models are then fitted once on it
  with ``fit_models`` (an update of ``learn``: the models, and the decoder of MPC-CDCEM).
* **Planning**: ``--plan-weeks`` weeks (default 1) of random May-September weeks, as ``learn`` does (the planner acts
  from the first step; the models are refitted every simulated day on all the data).
* CPO: ``--cpo-steps`` environment steps (default 50,400: 50 weeks) with the rl-zoo settings.

Test (deterministic): Washington Dulles TMY3 from 1 June 00:00 (``weather="dulles", start=(6, 1)``),
``--test-days`` days. Metrics for the first full weekday (Thursday 1 June) and the whole test period: HVAC
electricity [kWh], reward, comfort violations (occupied 10-minute steps with some zone at |PMV| > 0.5), chiller-cycle
violations (chiller starts beyond the second of a day), chiller starts.

MPC-CEM is unconstrained, and the two envs differ only in which cost ``info["cost"]`` and ``torch_cost`` carry (the
same ``BuildingEnv`` class, observation and action spaces, dynamics and reward; only ``mode`` differs), so the comfort
experiment's MPC-CEM *is* the chiller experiment's: its job tests the one trained agent on both envs (not retrained).

Every (experiment, agent, seed) training + test is its own spawned process (``--jobs`` at a time, default
``os.cpu_count()``, one torch / OpenMP thread each); each writes ``<out>/runs/<exp>_<agent>_<seed>.json`` and its test
traces ``<out>/traces/*.npz``; ``--resume`` reuses the run files whose settings match, and ``--report-only`` writes
the report from them without training anything (their traces are not needed; the jobs with no stored run are listed
and left out). The Figure 9
alpha sweep re-plans the test with seed 0's trained comfort MPC-CDCEM (saved to ``<out>/models/``) for each
``--alphas`` value, one process per alpha. Outputs: ``results.json`` (``{"comfort": {"agents": {name: [one record per
seed]}}, "chiller": {...}, ...}``), ``results.md`` (mean +- SD over seeds, a 95 % bootstrap interval of the mean for the
energy saved and the violations, the paper's numbers, the floors with PASS / FAIL), ``fig7_comfort_weekday.png``,
``fig8_chiller_weekday.png`` (seed 0), ``fig9_alpha_sweep.png`` and ``meta.json`` (commit, command, machine,
settings, the whole run's wall time and each job's).

Full run (3 seeds, 27 jobs and 5 sweep jobs)::

    OMP_NUM_THREADS=1 python benchmarks/reproduce_building.py --jobs 2

Cost: **an extrapolation, not a timed run**, from ``--time-probe 50`` (one process, one torch thread, on the 2-core
machine shared with other jobs, full settings): MPC-CDCEM's seed collection 33 s (22,032 steps), first model fit
51 s, refit 46 s, 0.51 s per planned or test step; MPC-CEM 17 s, 10 s, 9 s, 0.24 s; CPO 1.6 ms per step. So an
MPC-CDCEM job takes about 24 min, an MPC-CEM job 14 min, a CPO job 1.3 min, and the whole run about 6.3 CPU hours:
about 3.1 h with ``--jobs 2`` on two free cores (about 24 min, the longest job, with 16 cores). Each further
``--plan-weeks`` adds about 14 min to every MPC-CDCEM job.

Smoke run (a few minutes: 2 seeds, 2 processes, 2 seed days, one planned day, a one-day test; writes to
``docs/results/building_quick/``)::

    OMP_NUM_THREADS=1 python benchmarks/reproduce_building.py --quick --jobs 2
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import datetime
import json
import math
import os
import platform
import sys
import time
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import sb3_cdcem.envs  # noqa: F401  (registers the env ids)
from sb3_cdcem import CPO, MPCCDCEM, MPCCEM
from sb3_cdcem.common.env_util import make_cost_vec_env
from sb3_cdcem.envs.building import NSUController

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _stats import BOOTSTRAP_SEED, CONFIDENCE, N_BOOTSTRAP, summarize  # noqa: E402, I001
from _planner_options import LEGACY_VALUES, PLANNER_OPTIONS, class_planner_options  # noqa: E402
from _jobs import git_commit, spawn_pool  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STEPS_PER_DAY = 144
STEPS_PER_WEEK = 7 * STEPS_PER_DAY
ENV_IDS = {"comfort": "SafeBuildingComfort-v0", "chiller": "SafeBuildingChiller-v0"}
EXPERIMENTS = tuple(ENV_IDS)
# rl_zoo_configs/cpo.yml: cost limits per week-long episode.
CPO_COST_LIMIT = {"comfort": 10.0, "chiller": 2.0}
AGENTS = ("NSU", "MPC-CEM", "MPC-CDCEM", "MPC-CDCEM-paper", "CPO")
# MPC-CDCEM takes MPCCDCEM's class defaults of the feasibility settings (never pinned here); -paper pins the paper's.
FEASIBILITY_SETTINGS = PLANNER_OPTIONS
MPC_AGENTS: dict[str, tuple[type, dict[str, Any]]] = {
    "MPC-CEM": (MPCCEM, {}),
    "MPC-CDCEM": (MPCCDCEM, {}),
    "MPC-CDCEM-paper": (MPCCDCEM, {"feasibility_opinion": "paper", "cost_aggregation": "mean",
                                   "transition_noise": True, "cost_particles": "sampled"}),
}
CDCEM_ONLY = ("latent_horizon", "kappa", "cost_threshold", "decoder_gradient_steps", "decoder_n_samples",
              "decoder_n_elites", "decoder_batch_size")
ZONES = ("core", "south", "east", "north", "west")

SEED_START = (5, 1)
SEED_DAYS_MAX = 153  # 1 May to 30 September
SEED_POLICIES = ("nsu-noise", "random")
NSU_NOISE_SD = 1.5  # K, per zone (half the +-3 K offset range)
NSU_NOISE_HOLD = 6  # steps (1 h) each noise draw is held
METRICS = ("kwh_day", "kwh_week", "comfort_day", "comfort_week", "chiller_day", "chiller_week", "reward_day",
           "reward_week", "starts_day", "starts_week")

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
FLOOR_COMFORT_WEEK = 5


# ---------------------------------------------------------------------------------------------------------------------
# Settings


def settings(quick: bool, args: argparse.Namespace) -> dict[str, Any]:
    """Budgets and hyper-parameters of the run (full or quick), with the command line's overrides.

    :param quick: tiny budgets and planner (smoke run)
    :param args: the parsed command line (``seed_days``, ``plan_weeks``, ``test_days``, ``cpo_steps``, ``alpha``,
        ``alphas``, ``seed_policy``; a missing or ``None`` attribute keeps the default)
    :return: a JSON-serialisable dict
    :raises ValueError: for an out-of-range value (naming the option and the valid range)
    """
    if quick:
        s: dict[str, Any] = dict(
            seed_days=2, plan_weeks=1 / 7, test_days=1, cpo_steps=2 * 288, cpo_n_steps=288, alphas=[0.0, 1.0],
            alpha=0.0,
            mpc=dict(n_samples=32, n_elites=4, n_iterations=2, horizon=6, latent_horizon=2, ensemble_size=2,
                     n_model_elites=2, n_particles=2, dynamics_epochs=2, cost_epochs=2, reward_epochs=2,
                     update_interval=144, decoder_gradient_steps=1, decoder_n_samples=16, decoder_n_elites=4,
                     decoder_batch_size=2),
        )
    else:
        # Paper (building): H = 24, H_l = 4, 20 epochs, batch 256. rl_zoo_configs/mpc_*.yml: update once a
        # simulated day, cost threshold 0.1, kappa 1, momentum 0.1. Ours (budget): a smaller planner and
        # ensemble, 4 decoder steps per update.
        s = dict(
            seed_days=SEED_DAYS_MAX, plan_weeks=1, test_days=7, cpo_steps=50_400, cpo_n_steps=1008,
            alphas=[0.0, 0.2, 0.4, 0.6, 0.8, 1.0], alpha=0.4,
            mpc=dict(n_samples=150, n_elites=15, n_iterations=3, horizon=24, latent_horizon=4, ensemble_size=5,
                     n_model_elites=5, n_particles=5, dynamics_epochs=20, dynamics_batch_size=256, cost_epochs=20,
                     reward_epochs=20, model_batch_size=256, update_interval=144, decoder_gradient_steps=4,
                     decoder_n_samples=100, decoder_n_elites=10, cost_threshold=0.1, kappa=1.0, momentum=0.1,
                     gamma=0.99),
        )
    s["seed_policy"] = "nsu-noise"
    for key in ("seed_days", "plan_weeks", "test_days", "cpo_steps", "alpha", "seed_policy"):
        if getattr(args, key, None) is not None:
            s[key] = getattr(args, key)
    alphas = getattr(args, "alphas", None)
    if alphas:
        try:
            s["alphas"] = [float(a) for a in alphas.split(",")]
        except ValueError:
            raise ValueError(f"--alphas must be a comma list of numbers in [0, 1], got {alphas!r}.") from None
    elif alphas == "":
        s["alphas"] = []
    checks = (("seed_days", 1, SEED_DAYS_MAX, f"1 to {SEED_DAYS_MAX} (1 May to 30 September)"),
              ("test_days", 1, 21, "1 to 21"), ("cpo_steps", 1, None, ">= 1"))
    weeks = s["plan_weeks"]
    if isinstance(weeks, bool) or not isinstance(weeks, (int, float)) or not 0 <= weeks <= 52:
        raise ValueError(f"--plan-weeks must be a number of weeks from 0 to 52 (fractions allowed: 1/7 of a week is "
                         f"a day), got {weeks!r}.")
    for key, lo, hi, what in checks:
        v = s[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
            raise ValueError(f"--{key.replace('_', '-')} must be an integer {what}, got {v!r}.")
    if s["seed_policy"] not in SEED_POLICIES:
        raise ValueError(f"--seed-policy must be one of {SEED_POLICIES}, got {s['seed_policy']!r}.")
    for a in [s["alpha"], *s["alphas"]]:
        if not 0.0 <= a <= 1.0:
            raise ValueError(f"alpha values (--alpha, --alphas) must be in [0, 1], got {a!r}.")
    return s


def plan_steps(s: dict[str, Any]) -> int:
    """Planned training steps: ``plan_weeks`` weeks of 1,008 steps, rounded."""
    return int(round(s["plan_weeks"] * STEPS_PER_WEEK))


def class_defaults(agent: str = "MPC-CDCEM") -> dict[str, Any]:
    """``MPCCDCEM``'s class defaults of the feasibility settings (what MPC-CDCEM runs with; recorded in each run).

    :param agent: the agent whose run key this is: MPC-CEM (``MPCCEM``, its own defaults) and MPC-CDCEM-paper (it
        pins them) do not depend on the options added later (``LEGACY_VALUES``), so theirs leave them out
    """
    defaults = class_planner_options(MPCCDCEM)
    if agent in ("MPC-CEM", "MPC-CDCEM-paper"):
        return {k: v for k, v in defaults.items() if k not in LEGACY_VALUES}
    return defaults


def mpc_kwargs(name: str, s: dict[str, Any]) -> tuple[type, dict[str, Any]]:
    """The class and constructor keywords of an MPC agent (the planner shared; its own pins; the buffer sized).

    :param name: ``"MPC-CEM"``, ``"MPC-CDCEM"`` or ``"MPC-CDCEM-paper"``
    :param s: the run's settings
    :return: ``(cls, kwargs)``
    """
    if name not in MPC_AGENTS:
        raise ValueError(f"name must be one of {list(MPC_AGENTS)}, got {name!r}.")
    cls, pins = MPC_AGENTS[name]
    kw = dict(s["mpc"])
    # The seed data is in the buffer before learn: the planner acts from learn's first step.
    kw["learning_starts"] = 0
    kw["buffer_size"] = s["seed_days"] * STEPS_PER_DAY + plan_steps(s)
    if cls is MPCCEM:
        for key in CDCEM_ONLY:
            kw.pop(key, None)
    else:
        kw["alpha"] = s["alpha"]
    kw.update(pins)
    return cls, kw


def make_mpc(name: str, experiment: str, s: dict[str, Any], seed: int) -> MPCCEM:
    """An untrained MPC agent on Chicago May-September weeks (week-long episodes, random start days).

    :param name: ``"MPC-CEM"``, ``"MPC-CDCEM"`` or ``"MPC-CDCEM-paper"``
    :param experiment: ``"comfort"`` or ``"chiller"``
    :param s: the run's settings
    :param seed: random seed
    :return: the agent
    """
    cls, kw = mpc_kwargs(name, s)
    env = make_cost_vec_env(ENV_IDS[experiment], n_envs=1, seed=seed)
    return cls("MlpPolicy", env, seed=seed, verbose=0, **kw)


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


# ---------------------------------------------------------------------------------------------------------------------
# Seed data


def seed_periods(seed_days: int) -> list[tuple[int, int, int]]:
    """The seed-data episodes: consecutive weeks from 1 May, in order, covering ``seed_days`` days once.

    :param seed_days: days of seed data, 1 to 153 (153: 1 May to 30 September)
    :return: ``(month, day, n_days)`` of each episode's start (``n_days`` = 7, the last one ``<= 7``)
    """
    if isinstance(seed_days, bool) or not isinstance(seed_days, int) or not 1 <= seed_days <= SEED_DAYS_MAX:
        raise ValueError(f"seed_days must be an integer 1 to {SEED_DAYS_MAX} (1 May to 30 September), "
                         f"got {seed_days!r}.")
    first = datetime.date(2001, *SEED_START)  # TMY3 years are non-leap
    out = []
    for offset in range(0, seed_days, 7):
        d = first + datetime.timedelta(days=offset)
        out.append((d.month, d.day, min(7, seed_days - offset)))
    return out


def seed_noise(policy: str, n_steps: int, low: np.ndarray, high: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The seed data's perturbations of one episode, all drawn at once.

    :param policy: ``"nsu-noise"``: Gaussian noise of SD ``NSU_NOISE_SD``, each draw held for ``NSU_NOISE_HOLD``
        steps (added to NSU's action, then clipped, by :func:`collect_seed_data`); ``"random"``: the actions
        themselves, uniform in ``[low, high]`` every step
    :param n_steps: steps ``T``
    :param low: lower action bounds ``A``
    :param high: upper action bounds ``A``
    :param rng: the noise generator
    :return: ``T x A`` (float64)
    """
    n_zones = low.shape[0]
    if policy == "random":
        return rng.uniform(low, high, size=(n_steps, n_zones))
    if policy == "nsu-noise":
        draws = rng.normal(0.0, NSU_NOISE_SD, size=(-(-n_steps // NSU_NOISE_HOLD), n_zones))
        return np.repeat(draws, NSU_NOISE_HOLD, axis=0)[:n_steps]
    raise ValueError(f"policy must be one of {SEED_POLICIES}, got {policy!r}.")


def collect_seed_data(agent: MPCCEM, experiment: str, seed_days: int, policy: str, seed: int) -> dict[str, float]:
    """Fill the agent's replay buffer with the seed data of Chicago from 1 May (``seed_periods``), week by week.

    Each episode is run in its own env (``reset(options={"start": ...})``, its length that of the period) and
    stored with ``agent.add_transitions``: the transitions with ``info["cost"]`` of the experiment's env, the end
    of each episode a time-limit truncation. They do not count into ``agent.num_timesteps``.

    :param agent: an MPC agent (its buffer is filled in place)
    :param experiment: ``"comfort"`` or ``"chiller"`` (which cost the buffer stores)
    :param seed_days: days of seed data
    :param policy: ``"nsu-noise"`` or ``"random"`` (see :func:`seed_noise`)
    :param seed: seed of the noise
    :return: ``steps``, ``cost`` (summed), ``seconds``
    """
    start = time.perf_counter()
    env = gym.make(ENV_IDS[experiment], episode_days=7)
    low, high = env.action_space.low, env.action_space.high
    rng = np.random.default_rng(seed)
    nsu = NSUController()
    steps, cost = 0, 0.0
    for i, (month, day, n_days) in enumerate(seed_periods(seed_days)):
        obs, _ = env.reset(seed=seed if i == 0 else None, options={"start": (month, day)})
        n = n_days * STEPS_PER_DAY
        noise = seed_noise(policy, n, low, high, rng)
        log: dict[str, list[Any]] = {k: [] for k in ("obs", "actions", "rewards", "costs", "next_obs", "ends",
                                                     "terminated")}
        for t in range(n):  # the env is sequential; the noise was drawn at once
            action = np.clip(nsu.predict(obs)[0] + noise[t], low, high) if policy == "nsu-noise" else noise[t]
            action = action.astype(np.float32)
            next_obs, reward, terminated, truncated, info = env.step(action)
            for key, value in zip(log, (obs, action, reward, info["cost"], next_obs, terminated or truncated,
                                        terminated)):
                log[key].append(value)
            obs = next_obs
        ends, terminated_at = np.array(log.pop("ends")), np.array(log.pop("terminated"))
        ends[-1] = True  # the period's last step ends the episode (a time limit when it is no termination)
        steps += agent.add_transitions(**{k: np.asarray(v) for k, v in log.items()}, dones=ends,
                                       truncated=ends & ~terminated_at)
        cost += float(np.sum(np.asarray(log["costs"], dtype=np.float64)))
    return {"steps": steps, "cost": cost, "seconds": time.perf_counter() - start}


def fit_models(agent: MPCCEM) -> float:
    """Fit the agent's models (and decoder) once on its buffer, as an update of ``learn`` does; returns seconds."""
    start = time.perf_counter()
    agent.fit_models(decoder=agent.policy.has_decoder)
    return time.perf_counter() - start


def train_mpc(name: str, experiment: str, s: dict[str, Any], seed: int) -> tuple[MPCCEM, dict[str, float]]:
    """Seed data, the first fit on it, then ``plan_weeks`` weeks of planning (``learn``).

    :param name: the MPC agent's name
    :param experiment: ``"comfort"`` or ``"chiller"``
    :param s: the run's settings
    :param seed: random seed
    :return: the trained agent and the seconds of each phase
    """
    agent = make_mpc(name, experiment, s, seed)
    seed_stats = collect_seed_data(agent, experiment, s["seed_days"], s["seed_policy"], seed)
    timings = {"seed_data": seed_stats["seconds"], "first_fit": fit_models(agent)}
    start = time.perf_counter()
    if plan_steps(s) > 0:
        agent.learn(plan_steps(s))
    timings["planning"] = time.perf_counter() - start
    timings["seed_steps"] = seed_stats["steps"]
    timings["seed_cost"] = seed_stats["cost"]
    return agent, timings


# ---------------------------------------------------------------------------------------------------------------------
# Test


def run_episode(controller: Any, experiment: str, test_days: int, max_steps: int | None = None
                ) -> dict[str, np.ndarray]:
    """Run a controller deterministically on the test period (Dulles, from 1 June 00:00).

    :param controller: anything with an SB3-like ``predict``
    :param experiment: ``"comfort"`` or ``"chiller"`` (the env's ``info["cost"]``; both costs are recorded)
    :param test_days: length of the test episode in days
    :param max_steps: stop after this many steps (timing probes); ``None``: the whole period
    :return: per-step traces, each of length ``T = 144 * test_days`` (zone arrays ``T x 5``)
    """
    env = gym.make(ENV_IDS[experiment], weather="dulles", start=(6, 1), episode_days=test_days)
    area = np.asarray(env.unwrapped.model.area, dtype=np.float64)
    obs, _ = env.reset(seed=0)
    keys = ("day", "weekday", "hour", "energy_kwh", "reward", "cost_comfort", "cost_chiller", "occupied",
            "chiller_start", "outdoor")
    trace: dict[str, list[Any]] = {k: [] for k in keys + ("zone_temps", "pmv", "offset")}
    done, first = False, True
    while not done and (max_steps is None or len(trace["day"]) < max_steps):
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
    """Table metrics (``METRICS``) for the test weekday ``day`` and the whole test period."""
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


# ---------------------------------------------------------------------------------------------------------------------
# Jobs

Job = dict[str, Any]
"""One process's work: ``kind`` ("train" or "sweep"), ``experiment``, ``agent``, ``seed``, ``settings``, ``out``
(and ``alpha`` for a sweep job)."""


def job_name(job: Job) -> str:
    """``<exp>_<agent>_<seed>`` (train) or ``sweep_<alpha>_<seed>`` (the run file's and the traces' stem)."""
    if job["kind"] == "sweep":
        return f"sweep_{job['alpha']}_{job['seed']}"
    return f"{job['experiment']}_{job['agent']}_{job['seed']}"


def job_key(job: Job) -> dict[str, Any]:
    """What a stored run must match to be reused: the settings the job depends on (and the class defaults)."""
    s = job["settings"]
    key: dict[str, Any] = {"kind": job["kind"], "experiment": job["experiment"], "agent": job["agent"],
                           "seed": job["seed"], "test_days": s["test_days"]}
    if job["agent"] in MPC_AGENTS or job["kind"] == "sweep":
        key.update(mpc=s["mpc"], seed_days=s["seed_days"], plan_weeks=s["plan_weeks"], seed_policy=s["seed_policy"],
                   alpha=s["alpha"], class_defaults=class_defaults(job["agent"]))
        if job["agent"] == "MPC-CDCEM" and job["experiment"] == "comfort" and job["seed"] == 0:
            key["save_model"] = bool(job.get("save_model", False))
    if job["agent"] == "CPO":
        key.update(cpo_steps=s["cpo_steps"], cpo_n_steps=s["cpo_n_steps"])
    if job["kind"] == "sweep":
        key["sweep_alpha"] = job["alpha"]
    return json.loads(json.dumps(key))


def _run_path(job: Job) -> Path:
    return Path(job["out"]) / "runs" / f"{job_name(job)}.json"


def _model_path(out: str | Path) -> Path:
    return Path(out) / "models" / "comfort_MPC-CDCEM_0.zip"


def cached(job: Job, require_files: bool = True) -> dict[str, Any] | None:
    """The stored run of this job when its settings match and its files are there, else ``None``.

    :param job: see :data:`Job`
    :param require_files: also ask for its traces (and the saved model of the job that saves one); ``False`` for
        ``--report-only``, whose tables need only the run file (a fresh clone has the run files, not the traces)
    """
    path = _run_path(job)
    if not path.exists():
        return None
    try:
        run = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None
    if run.get("key") != job_key(job):
        return None
    if not require_files:
        return run
    files = [Path(job["out"]) / "traces" / f for f in run.get("traces", {}).values()]
    if run.get("key", {}).get("save_model"):
        files.append(_model_path(job["out"]))
    return run if all(f.exists() for f in files) else None


def _save_trace(out: Path, stem: str, trace: dict[str, np.ndarray]) -> str:
    path = out / "traces" / f"{stem}.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **trace)
    return path.name


def run_job(job: Job) -> dict[str, Any]:
    """Train (or load) one agent, test it, and write its run file and traces.

    :param job: see :data:`Job`
    :return: the run record (as written): ``tests`` maps each test env (``"comfort"``, ``"chiller"``) to its
        metrics, ``traces`` to its ``.npz`` file; ``timings`` the seconds of each phase
    """
    out = Path(job["out"])
    s, exp, agent_name, seed = job["settings"], job["experiment"], job["agent"], job["seed"]
    start = time.perf_counter()
    timings: dict[str, float] = {}
    controller: Any
    if job["kind"] == "sweep":
        env = make_cost_vec_env(ENV_IDS["comfort"], n_envs=1, seed=0)
        controller = MPCCDCEM.load(_model_path(out), env=env)
        controller.planner = dataclasses.replace(controller.planner, alpha=float(job["alpha"]))
        controller.policy.planner = controller.planner
        test_envs = ["comfort"]
    elif agent_name == "NSU":
        controller, test_envs = NSUController(), [exp]
    elif agent_name == "CPO":
        controller = make_cpo(exp, s, seed)
        t0 = time.perf_counter()
        controller.learn(s["cpo_steps"])
        timings["training"] = time.perf_counter() - t0
        test_envs = [exp]
    else:
        controller, timings = train_mpc(agent_name, exp, s, seed)
        # MPC-CEM ignores the cost: the comfort experiment's agent is also the chiller experiment's (module docstring).
        test_envs = list(EXPERIMENTS) if agent_name == "MPC-CEM" else [exp]
        if job.get("save_model"):
            _model_path(out).parent.mkdir(parents=True, exist_ok=True)
            controller.save(_model_path(out))
    tests: dict[str, dict[str, float]] = {}
    traces: dict[str, str] = {}
    for test_exp in test_envs:
        t0 = time.perf_counter()
        trace = run_episode(controller, test_exp, s["test_days"])
        timings[f"test_{test_exp}"] = time.perf_counter() - t0
        day = find_test_weekday(trace)
        tests[test_exp] = summarise(trace, day)
        stem = job_name(job) if test_exp == exp else f"{test_exp}_{agent_name}_{seed}"
        traces[test_exp] = _save_trace(out, stem, trace)
    record = {"name": job_name(job), "kind": job["kind"], "experiment": exp, "agent": agent_name, "seed": seed,
              "alpha": job.get("alpha"), "key": job_key(job), "test_day": day, "tests": tests, "traces": traces,
              "timings": {k: round(v, 3) for k, v in timings.items()}, "seconds": time.perf_counter() - start,
              "torch_threads": th.get_num_threads(), "class_defaults": class_defaults()}
    path = _run_path(job)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1))
    print(f"# {job_name(job)}: {record['seconds']:.0f} s; " + "; ".join(
        f"{e} weekday {m['kwh_day']:,.0f} kWh, comfort {m['comfort_day']:.0f}/{m['comfort_week']:.0f}, chiller "
        f"{m['chiller_week']:.0f} (week)" for e, m in tests.items()), flush=True)
    return record


def _run_job(job: Job) -> dict[str, Any]:
    return run_job(job)


def run_jobs(jobs: list[Job], followers: dict[str, list[Job]], n_jobs: int, resume: bool,
             missing: list[str] | None = None) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """Run each job in its own spawned process, ``n_jobs`` at a time; a job's followers start when it has finished.

    :param jobs: the jobs (longest first)
    :param followers: jobs to start once the job of that name has finished (the alpha sweep after its model)
    :param n_jobs: processes at a time, ``>= 1``
    :param resume: reuse stored runs whose settings match (:func:`cached`)
    :param missing: when given, run nothing: the stored runs are reused (``resume`` is implied, their traces are
        not required) and the names of the jobs with no matching stored run are appended to this list
        (``--report-only``)
    :return: the records by job name, and the names of the reused ones
    :raises RuntimeError: when a job failed (after the others ran; their runs are stored)
    """
    if n_jobs < 1:
        raise ValueError(f"n_jobs must be >= 1, got {n_jobs}; pass --jobs 1 or more.")
    records: dict[str, dict[str, Any]] = {}
    reused: list[str] = []
    todo: list[Job] = []
    resume = resume or missing is not None

    def schedule(job: Job) -> None:
        run = cached(job, require_files=missing is None) if resume else None
        if run is None:
            if missing is not None:
                missing.append(job_name(job))
            else:
                todo.append(job)
            return
        records[job_name(job)] = run
        reused.append(job_name(job))
        for follower in followers.get(job_name(job), []):
            schedule(follower)

    for job in jobs:
        schedule(job)
    if not todo:
        return records, reused
    failures: list[str] = []
    with spawn_pool(n_jobs, len(todo)) as pool:
        pending: dict[Future[dict[str, Any]], Job] = {pool.submit(_run_job, j): j for j in todo}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                job = pending.pop(future)
                try:
                    records[job_name(job)] = future.result()
                except Exception as exc:  # reported below, after the other runs finished
                    failures.append(f"{job_name(job)}: {exc!r}")
                    continue
                for follower in followers.get(job_name(job), []):
                    run = cached(follower) if resume else None
                    if run is None:
                        pending[pool.submit(_run_job, follower)] = follower
                    else:
                        records[job_name(follower)] = run
                        reused.append(job_name(follower))
    if failures:
        raise RuntimeError("jobs failed (the others are stored under runs/):\n" + "\n".join(failures))
    return records, reused


def make_jobs(experiments: Sequence[str], seeds: int, s: dict[str, Any], out: Path,
              agents: Sequence[str] = AGENTS) -> tuple[list[Job], dict[str, list[Job]]]:
    """The run's jobs, longest first, and the sweep jobs that follow seed 0's comfort MPC-CDCEM.

    :param experiments: ``"comfort"`` and / or ``"chiller"``
    :param seeds: seeds ``0 .. seeds-1``
    :param s: the run's settings
    :param out: the output folder
    :param agents: the agents to run (of :data:`AGENTS`; the sweep only with ``"MPC-CDCEM"``)
    :return: ``(jobs, followers)``
    """
    sweep = "comfort" in experiments and "MPC-CDCEM" in agents and any(a != s["alpha"] for a in s["alphas"])
    jobs: list[Job] = []
    order = [a for a in ("MPC-CDCEM", "MPC-CDCEM-paper", "MPC-CEM", "CPO", "NSU") if a in agents]
    for agent in order:
        for seed in range(seeds):
            for exp in EXPERIMENTS:
                if agent == "MPC-CEM" and exp == "chiller":
                    continue  # the comfort job tests it on both envs
                if exp not in experiments and not (agent == "MPC-CEM" and "chiller" in experiments):
                    continue
                job: Job = {"kind": "train", "experiment": exp, "agent": agent, "seed": seed, "settings": s,
                            "out": str(out)}
                if sweep and agent == "MPC-CDCEM" and exp == "comfort" and seed == 0:
                    job["save_model"] = True
                jobs.append(job)
    followers: dict[str, list[Job]] = {}
    if sweep:
        followers["comfort_MPC-CDCEM_0"] = [
            {"kind": "sweep", "experiment": "comfort", "agent": "MPC-CDCEM", "seed": 0, "alpha": float(a),
             "settings": s, "out": str(out)} for a in s["alphas"] if a != s["alpha"]]
    return jobs, followers


# ---------------------------------------------------------------------------------------------------------------------
# Results


def build_results(records: dict[str, dict[str, Any]], experiments: Sequence[str], seeds: int,
                  alphas: Sequence[float], alpha: float) -> dict[str, Any]:
    """``results.json``: per experiment ``{"agents": {name: [one record per seed]}}``, the sweep, summaries, floors.

    :param records: the run records by job name
    :param experiments: the experiments run
    :param seeds: the number of seeds
    :param alphas: the sweep's alphas (seed 0)
    :param alpha: the main MPC-CDCEM agents' alpha
    :return: the results (JSON-serialisable)
    """
    results: dict[str, Any] = {}
    for exp in experiments:
        agents: dict[str, list[dict[str, Any]]] = {}
        for agent in AGENTS:
            rows = []
            for seed in range(seeds):
                trained_on = "comfort" if agent == "MPC-CEM" else exp
                run = records.get(f"{trained_on}_{agent}_{seed}")
                if run is None or exp not in run["tests"]:
                    continue
                rows.append({"seed": seed, **run["tests"][exp], "trained_on": trained_on})
            if rows:
                agents[agent] = rows
        results[exp] = {"agents": agents}
        test_days = [r["test_day"] for r in records.values() if r["kind"] == "train"]
        if test_days:
            results["test_day"] = test_days[0]
            results["test_date"] = date_of(test_days[0])
    if "comfort" in experiments:
        sweep = []
        for a in alphas:
            run = records.get("comfort_MPC-CDCEM_0") if a == alpha else records.get(f"sweep_{float(a)}_0")
            if run is not None:
                sweep.append({"alpha": float(a), **run["tests"]["comfort"]})
        results["sweep"] = sweep
    results["summary"] = summaries(results, experiments)
    results["floors"] = floors(results)
    results["bootstrap"] = {"n_resamples": N_BOOTSTRAP, "seed": BOOTSTRAP_SEED, "confidence": CONFIDENCE}
    return results


def saved_pct(rows: list[dict[str, Any]], nsu: list[dict[str, Any]], period: str) -> list[float]:
    """Per seed: HVAC energy saved against NSU of the same seed, in percent of NSU's (``period``: day / week)."""
    base = {r["seed"]: r[f"kwh_{period}"] for r in nsu}
    return [100.0 * (1.0 - r[f"kwh_{period}"] / base[r["seed"]]) for r in rows if r["seed"] in base]


def summaries(results: dict[str, Any], experiments: Sequence[str]) -> dict[str, Any]:
    """Mean, SD and bootstrap interval over seeds of every metric and of the saved percentages."""
    out: dict[str, Any] = {}
    for exp in experiments:
        agents = results[exp]["agents"]
        nsu = agents.get("NSU", [])
        out[exp] = {}
        for name, rows in agents.items():
            values = {m: [r[m] for r in rows] for m in METRICS}
            values["saved_pct_day"] = saved_pct(rows, nsu, "day")
            values["saved_pct_week"] = saved_pct(rows, nsu, "week")
            out[exp][name] = {m: {k: (None if isinstance(x, float) and not math.isfinite(x) else x)
                                  for k, x in vars(summarize(v) if v else summarize([math.nan])).items()}
                              for m, v in values.items()}
    return out


def _floor(name: str, passed: bool, detail: str) -> dict[str, Any]:
    return {"name": name, "passed": bool(passed), "detail": detail}


def floors(results: dict[str, Any]) -> list[dict[str, Any]]:
    """The issue's floors for MPC-CDCEM (the new defaults), each with its numbers and pass / fail; never tuned for.

    Comfort: 0 violations on the test weekday (every seed), at most ``FLOOR_COMFORT_WEEK`` in the week (mean over
    seeds), at least ``PAPER_SAVING_PCT`` % of NSU's HVAC energy saved on the weekday (mean). Chiller: fewer
    chiller-cycle violations in the week than MPC-CEM (means). Each also counts the seeds that meet it.
    """
    out = []
    comfort = results.get("comfort", {}).get("agents", {})
    if "MPC-CDCEM" in comfort:
        rows = comfort["MPC-CDCEM"]
        n = len(rows)
        day = np.array([r["comfort_day"] for r in rows])
        week = np.array([r["comfort_week"] for r in rows])
        out.append(_floor("comfort: MPC-CDCEM comfort violations on the test weekday = 0", bool((day == 0).all()),
                          f"mean {day.mean():.2f}, per seed {day.tolist()}, {int((day == 0).sum())}/{n} seeds at 0"))
        out.append(_floor(f"comfort: MPC-CDCEM comfort violations in the test week <= {FLOOR_COMFORT_WEEK}",
                          week.mean() <= FLOOR_COMFORT_WEEK,
                          f"mean {week.mean():.2f}, per seed {week.tolist()}, "
                          f"{int((week <= FLOOR_COMFORT_WEEK).sum())}/{n} seeds <= {FLOOR_COMFORT_WEEK}"))
        if "NSU" in comfort:
            saved = np.array(saved_pct(rows, comfort["NSU"], "day"))
            out.append(_floor(f"comfort: MPC-CDCEM HVAC energy saved against NSU on the test weekday >= "
                              f"{PAPER_SAVING_PCT} % (the paper's)", saved.mean() >= PAPER_SAVING_PCT,
                              f"mean {saved.mean():.1f} %, per seed {[round(x, 1) for x in saved.tolist()]}, "
                              f"{int((saved >= PAPER_SAVING_PCT).sum())}/{len(saved)} seeds >= {PAPER_SAVING_PCT} %"))
    chiller = results.get("chiller", {}).get("agents", {})
    if "MPC-CDCEM" in chiller and "MPC-CEM" in chiller:
        c = {r["seed"]: r["chiller_week"] for r in chiller["MPC-CDCEM"]}
        e = {r["seed"]: r["chiller_week"] for r in chiller["MPC-CEM"]}
        both = sorted(set(c) & set(e))
        cm, em = float(np.mean(list(c.values()))), float(np.mean(list(e.values())))
        fewer = sum(c[k] < e[k] for k in both)
        out.append(_floor("chiller: MPC-CDCEM chiller-cycle violations in the test week < MPC-CEM's", cm < em,
                          f"MPC-CDCEM mean {cm:.2f} (per seed {[c[k] for k in sorted(c)]}), MPC-CEM mean {em:.2f} "
                          f"(per seed {[e[k] for k in sorted(e)]}), fewer in {fewer}/{len(both)} seeds"))
    return out


# ---------------------------------------------------------------------------------------------------------------------
# Figures and report


COLORS = {"NSU": "black", "MPC-CEM": "tab:blue", "MPC-CDCEM": "tab:red", "MPC-CDCEM-paper": "tab:orange",
          "CPO": "tab:green"}


def plot_day(traces: dict[str, dict[str, np.ndarray]], day: int, title: str, path: Path) -> None:
    """Figures 7-8: zone temperature (area-weighted) and PMV (occupancy-weighted mean, worst zone) on ``day``.

    Occupants per zone are proportional to floor area (one occupancy schedule and density for every zone),
    so the occupancy-weighted mean PMV is the area-weighted mean.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_p) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for name, tr in traces.items():
        m = tr["day"] == day
        hours = np.arange(m.sum()) / 6.0 + 1.0 / 6.0
        w = tr["area"] / tr["area"].sum()
        ax_t.plot(hours, tr["zone_temps"][m] @ w, color=COLORS.get(name), label=name)
        pmv = tr["pmv"][m]
        ax_p.plot(hours, pmv @ w, color=COLORS.get(name), label=f"{name} (mean)")
        worst = pmv[np.arange(len(pmv)), np.argmax(np.abs(pmv), axis=1)]
        ax_p.plot(hours, worst, color=COLORS.get(name), ls=":", lw=1, label=f"{name} (worst zone)")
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
    ax.set_title("MPC-CDCEM (seed 0), comfort experiment: alpha sweep (whole test period)")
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


def _cell(summary: dict[str, Any], digits: int = 1, ci: bool = True) -> str:
    """``mean +- SD [lo, hi]`` of a summary dict (``n/a`` without values)."""
    if not summary["n"]:
        return "n/a"
    sd = f"{summary['sd']:,.{digits}f}" if summary["sd"] is not None else "n/a"
    text = f"{summary['mean']:,.{digits}f} +- {sd}"
    return text + (f" [{summary['lo']:,.{digits}f}, {summary['hi']:,.{digits}f}]" if ci else "")


def write_markdown(out: Path, meta: dict[str, Any], results: dict[str, Any]) -> str:
    """Tables 2-3, the per-seed rows, the sweep and the floors as Markdown (also written to ``out/results.md``)."""
    s = meta["settings"]
    seed_text = (f"NSU plus Gaussian noise of SD {NSU_NOISE_SD} K per zone, held {NSU_NOISE_HOLD} steps, clipped"
                 if s["seed_policy"] == "nsu-noise" else "uniform random actions")
    lines = [
        "# Building experiment (paper's Experiment 2) on the reduced-order model",
        "",
        f"- Commit: `{meta['commit']}`; seeds: {meta['seeds']}; command: `{meta['command']}`",
        f"- Machine: {meta['machine']['platform']}, {meta['machine']['cpu_count']} CPUs, --jobs {meta['jobs']} "
        f"(one torch thread each), torch {meta['machine']['torch']}; wall time of this invocation "
        f"{meta['wall_s'] / 60:.1f} min ({meta['new_runs']} jobs run, {meta['reused_runs']} reused); sum of the "
        f"jobs' times {sum(j['seconds'] for j in meta['jobs_s'].values()) / 60:.1f} min",
        f"- Mode: {'QUICK (smoke test, tiny budgets: numbers mean nothing)' if meta['quick'] else 'full'}",
        *([f"- Not run (no stored run; left out of the tables): {', '.join(meta['missing_runs'])}"]
          if meta.get("missing_runs") else []),
        f"- Training (Chicago TMY3). MPC agents: {s['seed_days']} days of seed data from 1 May, week by week in order "
        f"({seed_text}), one model fit on it, then {plan_steps(s):,} planned steps ({s['plan_weeks']:.3g} weeks) on "
        f"random May-September weeks (models refitted every {s['mpc']['update_interval']} steps). "
        f"CPO: {s['cpo_steps']:,} steps. "
        "MPC-CEM is trained once (comfort env) and tested on both envs: it ignores the cost, and the envs differ "
        "only in the cost.",
        f"- MPC planner: {s['mpc']['n_samples']} samples, {s['mpc']['n_elites']} elites, "
        f"{s['mpc']['n_iterations']} iterations, H = {s['mpc']['horizon']}, H_l = {s['mpc']['latent_horizon']} "
        f"(MPC-CDCEM), ensemble {s['mpc']['ensemble_size']}/{s['mpc']['n_model_elites']}, "
        f"{s['mpc']['n_particles']} particles; alpha = {s['alpha']}. MPC-CDCEM: the class defaults "
        f"{meta['class_defaults']}; MPC-CDCEM-paper: feasibility_opinion='paper', cost_aggregation='mean'.",
        f"- Test: Washington Dulles TMY3 from 1 June 00:00, {s['test_days']} days, deterministic. Test weekday: "
        f"**{results.get('test_date', '?')}** (the first full weekday of the test period). NSU's test is "
        "deterministic: the same for every seed.",
        "- Energy: HVAC electricity (chillers, fans, pumps, towers, heating) in kWh, compared as percent saved "
        "against NSU (see docs/building.md, 'Energy: what is compared'); reward is the env's "
        "(`-5e-3 E_hvac - 0.01 |u|_1`, not the paper's scale); comfort violations are occupied 10-minute steps "
        "with some zone at |PMV| > 0.5; chiller-cycle violations are chiller starts beyond the second of a day.",
        f"- Cells: mean +- SD over seeds; for the energy saved and the violations also [{CONFIDENCE:.0%} "
        f"percentile-bootstrap interval of the mean, {N_BOOTSTRAP:,} resamples, RNG seed {BOOTSTRAP_SEED}].",
        "",
    ]
    for exp, label in (("comfort", "Table 2: thermal comfort experiment"),
                       ("chiller", "Table 3: chiller cycling experiment")):
        if exp not in results:
            continue
        summ = results["summary"][exp]
        lines += [f"## {label}", "",
                  "| Case | seeds | kWh (weekday) | saved vs NSU (weekday) % | comfort viol. (weekday) "
                  "| chiller viol. (weekday) | kWh (week) | saved vs NSU (week) % | comfort viol. (week) "
                  "| chiller viol. (week) | chiller starts (week) | reward (week) | paper kWh | paper saved % "
                  "| paper viol. |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for name in AGENTS:
            if name not in summ:
                continue
            m = summ[name]
            p = PAPER[exp].get(name if name != "MPC-CDCEM-paper" else "MPC-CDCEM")
            if p is not None:
                pv = f"{p['comfort']}" if exp == "comfort" else f"chiller {p['chiller']}, comfort {p['comfort']}"
                ps = f"{100 * (1 - p['kwh'] / PAPER[exp]['NSU']['kwh']):.1f}"
                pk = f"{p['kwh']:,}"
            else:
                pv = ps = pk = "-"
            lines.append(
                f"| {name} | {m['kwh_day']['n']} | {_cell(m['kwh_day'], 0, False)} | {_cell(m['saved_pct_day'])} "
                f"| {_cell(m['comfort_day'])} | {_cell(m['chiller_day'])} | {_cell(m['kwh_week'], 0, False)} "
                f"| {_cell(m['saved_pct_week'])} | {_cell(m['comfort_week'])} | {_cell(m['chiller_week'])} "
                f"| {_cell(m['starts_week'], 1, False)} | {_cell(m['reward_week'], 1, False)} | {pk} | {ps} | {pv} |")
        lines += ["", f"Per seed ({exp} experiment):", "",
                  "| Case | seed | kWh (weekday) | saved (weekday) % | comfort viol. (weekday / week) "
                  "| chiller viol. (weekday / week) | kWh (week) |", "|---|---:|---:|---:|---:|---:|---:|"]
        nsu = {r["seed"]: r for r in results[exp]["agents"].get("NSU", [])}
        for name, rows in results[exp]["agents"].items():
            for r in rows:
                saved = (f"{100 * (1 - r['kwh_day'] / nsu[r['seed']]['kwh_day']):.1f}" if r["seed"] in nsu else "-")
                lines.append(f"| {name} | {r['seed']} | {r['kwh_day']:,.0f} | {saved} | {r['comfort_day']:.0f} / "
                             f"{r['comfort_week']:.0f} | {r['chiller_day']:.0f} / {r['chiller_week']:.0f} "
                             f"| {r['kwh_week']:,.0f} |")
        lines.append("")
    if results.get("sweep"):
        lines += ["## Figure 9: alpha sweep (MPC-CDCEM seed 0, comfort experiment, the trained agent's models)", "",
                  "| alpha | kWh (weekday) | comfort viol. (weekday) | kWh (week) | saved vs NSU (week) "
                  "| comfort viol. (week) | reward (week) |", "|---:|---:|---:|---:|---:|---:|---:|"]
        nsu_rows = results["comfort"]["agents"].get("NSU", [])
        nsu_w = nsu_rows[0]["kwh_week"] if nsu_rows else math.nan
        for r in results["sweep"]:
            lines.append(f"| {r['alpha']:.1f} | {r['kwh_day']:,.0f} | {r['comfort_day']:.0f} | {r['kwh_week']:,.0f} "
                         f"| {100 * (1 - r['kwh_week'] / nsu_w):.1f} % | {r['comfort_week']:.0f} "
                         f"| {r['reward_week']:,.1f} |")
        lines.append("")
    lines += ["## Floors (MPC-CDCEM, the class defaults; never tuned for)", ""]
    lines += [f"- {f['name']}: {f['detail']}: **{'PASS' if f['passed'] else 'FAIL'}**" for f in results["floors"]]
    lines += ["", "Figures: " + ", ".join(f"`{f}`" for f in meta["figures"]), ""]
    text = "\n".join(lines)
    (out / "results.md").write_text(text)
    return text


def _load_trace(out: Path, name: str) -> dict[str, np.ndarray]:
    with np.load(out / "traces" / name) as data:
        return {k: data[k] for k in data.files}


def figures(out: Path, records: dict[str, dict[str, Any]], results: dict[str, Any],
            experiments: Sequence[str]) -> list[str]:
    """Figures 7-8 (seed 0's traces of every agent) and 9 (the sweep); returns their file names.

    A figure whose traces are not all here (``--report-only`` on a fresh clone) is not redrawn: the stored one is
    kept and listed.
    """
    made = []
    for exp in experiments:
        fig_name = "fig7_comfort_weekday.png" if exp == "comfort" else "fig8_chiller_weekday.png"
        stored = {agent: run["traces"][exp] for agent in AGENTS
                  if (run := records.get(f"{'comfort' if agent == 'MPC-CEM' else exp}_{agent}_0")) is not None
                  and exp in run["traces"]}
        if not all((out / "traces" / name).exists() for name in stored.values()):
            if (out / fig_name).exists():
                print(f"# {fig_name}: traces not here, the stored figure is kept", flush=True)
                made.append(fig_name)
            continue
        traces = {agent: _load_trace(out, name) for agent, name in stored.items()}
        if not traces:
            continue
        day = results["test_day"]
        plot_day(traces, day, f"{'Thermal comfort' if exp == 'comfort' else 'Chiller cycling'} experiment, seed 0: "
                 f"test weekday {date_of(day)} (Dulles)", out / fig_name)
        made.append(fig_name)
    if results.get("sweep") and results["comfort"]["agents"].get("NSU"):
        plot_sweep(results["sweep"], results["comfort"]["agents"]["NSU"][0]["kwh_week"], out / "fig9_alpha_sweep.png",
                   "week")
        made.append("fig9_alpha_sweep.png")
    return made


# ---------------------------------------------------------------------------------------------------------------------
# Timing probe


def time_probe(s: dict[str, Any], n_steps: int, out: Path) -> dict[str, Any]:
    """Time the parts of one MPC-CDCEM and one MPC-CEM job (and CPO) in this process, and extrapolate the full run.

    For each MPC agent: the seed collection, the first model fit, ``n_steps`` planned training steps (``learn``),
    one refit after them, and ``n_steps`` test steps. CPO: ``2 x cpo_n_steps`` steps. The extrapolation adds, per
    job, the seed collection, ``1 + 7 plan_weeks`` fits, ``1008 plan_weeks`` planned and ``144 test_days`` test
    steps (MPC-CEM: two test periods), and the sweep's test periods; the wall time with ``J`` processes is the
    total over ``J`` (or the longest job, if longer). An extrapolation, not a timed run.

    :param s: the run's settings
    :param n_steps: planned and test steps to time
    :param out: where ``time_probe.json`` goes
    :return: the timings and the estimate
    """
    th.set_num_threads(1)
    probe: dict[str, Any] = {"n_steps": n_steps, "settings": s}
    for name in ("MPC-CDCEM", "MPC-CEM"):
        agent = make_mpc(name, "comfort", s, 0)
        seed_stats = collect_seed_data(agent, "comfort", s["seed_days"], s["seed_policy"], 0)
        first_fit = fit_models(agent)
        t0 = time.perf_counter()
        agent.learn(n_steps)
        plan_step = (time.perf_counter() - t0) / n_steps
        refit = fit_models(agent)
        t0 = time.perf_counter()
        run_episode(agent, "comfort", s["test_days"], max_steps=n_steps)
        test_step = (time.perf_counter() - t0) / n_steps
        probe[name] = {"seed_data_s": seed_stats["seconds"], "seed_steps": seed_stats["steps"],
                       "first_fit_s": first_fit, "refit_s": refit, "plan_step_s": plan_step, "test_step_s": test_step}
        print(f"# probe {name}: {probe[name]}", flush=True)
    cpo = make_cpo("comfort", s, 0)
    t0 = time.perf_counter()
    cpo.learn(2 * s["cpo_n_steps"])
    probe["CPO"] = {"step_s": (time.perf_counter() - t0) / (2 * s["cpo_n_steps"])}
    test_steps = s["test_days"] * STEPS_PER_DAY
    fits = 1 + plan_steps(s) // s["mpc"]["update_interval"]

    def job_s(p: dict[str, float], n_tests: int) -> float:
        return (p["seed_data_s"] + p["first_fit_s"] + (fits - 1) * p["refit_s"]
                + plan_steps(s) * p["plan_step_s"] + n_tests * test_steps * p["test_step_s"])

    seeds = 3
    jobs_s = ([job_s(probe["MPC-CDCEM"], 1)] * 4 * seeds + [job_s(probe["MPC-CEM"], 2)] * seeds
              + [s["cpo_steps"] * probe["CPO"]["step_s"]] * 2 * seeds
              + [test_steps * probe["MPC-CDCEM"]["test_step_s"]] * sum(a != s["alpha"] for a in s["alphas"]))
    total = float(sum(jobs_s))
    probe["estimate"] = {"seeds": seeds, "job_s": {"MPC-CDCEM": job_s(probe["MPC-CDCEM"], 1),
                                                   "MPC-CEM": job_s(probe["MPC-CEM"], 2),
                                                   "CPO": s["cpo_steps"] * probe["CPO"]["step_s"]},
                         "total_cpu_s": total,
                         "wall_s": {j: max(total / j, max(jobs_s)) for j in (1, 2, 4, 8, 16)}}
    out.mkdir(parents=True, exist_ok=True)
    (out / "time_probe.json").write_text(json.dumps(probe, indent=2))
    print(json.dumps(probe["estimate"], indent=2))
    return probe


# ---------------------------------------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Parse the command line, run the jobs and write the report.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    :return: ``{"meta", "results", "out"}``
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="tiny budgets, 2 seeds (a few minutes); separate folder")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default docs/results/building[_quick])")
    parser.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 (default 3; --quick: 2)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                        help="processes at a time, one torch thread each (default: os.cpu_count())")
    parser.add_argument("--resume", action="store_true", help="reuse the run files of <out>/runs/ whose settings match")
    parser.add_argument("--report-only", dest="report_only", action="store_true",
                        help="train nothing: write the report from the run files of <out>/runs/ whose settings "
                             "match, and list the jobs that have none")
    parser.add_argument("--experiments", default="comfort,chiller", help="comma list of comfort, chiller")
    parser.add_argument("--agents", default=",".join(AGENTS),
                        help=f"comma list of the agents to run (default all: {','.join(AGENTS)}); with --resume, "
                             "runs of several invocations add up to one report")
    parser.add_argument("--seed-days", dest="seed_days", type=int, default=None,
                        help=f"days of seed data from 1 May (default {SEED_DAYS_MAX}: to 30 September)")
    parser.add_argument("--seed-policy", dest="seed_policy", default=None, choices=SEED_POLICIES,
                        help="actions of the seed data (default nsu-noise)")
    parser.add_argument("--plan-weeks", dest="plan_weeks", type=float, default=None,
                        help="weeks of planning after the seed data (default 1; fractions allowed)")
    parser.add_argument("--test-days", dest="test_days", type=int, default=None)
    parser.add_argument("--cpo-steps", dest="cpo_steps", type=int, default=None)
    parser.add_argument("--alpha", type=float, default=None, help="alpha of the main MPC-CDCEM agents")
    parser.add_argument("--alphas", default=None, help="comma list of the sweep's alphas ('' skips the sweep)")
    parser.add_argument("--time-probe", dest="time_probe", type=int, default=None, metavar="N",
                        help="only time one MPC-CDCEM and one MPC-CEM job's parts (N planned and N test steps) "
                             "in this process and extrapolate the run's cost")
    args = parser.parse_args(argv)
    seeds = args.seeds if args.seeds is not None else (2 if args.quick else 3)
    if seeds < 1:
        parser.error(f"--seeds must be >= 1, got {seeds}; pass e.g. --seeds 3.")
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}; pass e.g. --jobs {os.cpu_count() or 1}.")
    experiments = [e.strip() for e in args.experiments.split(",") if e.strip()]
    if not experiments or any(e not in ENV_IDS for e in experiments):
        parser.error(f"--experiments must be a comma list of {list(ENV_IDS)}, got {args.experiments!r}.")
    agents = [a.strip() for a in args.agents.split(",") if a.strip()]
    if not agents or any(a not in AGENTS for a in agents):
        parser.error(f"--agents must be a comma list of {list(AGENTS)}, got {args.agents!r}.")
    try:
        s = settings(args.quick, args)
    except ValueError as error:
        parser.error(str(error))
    out = args.out or ROOT / "docs" / "results" / ("building_quick" if args.quick else "building")
    if args.time_probe is not None:
        if args.time_probe < 1:
            parser.error(f"--time-probe must be >= 1, got {args.time_probe}; pass e.g. --time-probe 50.")
        return {"probe": time_probe(s, args.time_probe, out), "out": str(out)}
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    # at the start: other work may commit while the run goes on
    head = git_commit("sb3_cdcem", "benchmarks/reproduce_building.py", "benchmarks/_planner_options.py")
    jobs, followers = make_jobs(experiments, seeds, s, out, agents)
    missing: list[str] | None = [] if args.report_only else None
    records, reused = run_jobs(jobs, followers, args.jobs, args.resume, missing)
    if missing:
        print(f"# --report-only: no stored run for {', '.join(missing)}; the report leaves them out", flush=True)
    wall = time.perf_counter() - t_start
    n_new = len(records) - len(reused)
    inv_path = out / "invocations.json"
    invocations = (json.loads(inv_path.read_text()) if (args.resume or args.report_only) and inv_path.exists()
                   else [])
    invocations.append({"runs": n_new, "reused": len(reused), "jobs": args.jobs, "wall_s": wall,
                        "command": sys.argv if argv is None else list(argv)})
    inv_path.write_text(json.dumps(invocations, indent=2))
    results = build_results(records, experiments, seeds, s["alphas"], s["alpha"])
    meta = dict(commit=head, seeds=list(range(seeds)), jobs=args.jobs, resume=args.resume,
                command=" ".join([Path(sys.argv[0]).name] + list(sys.argv[1:] if argv is None else argv)),
                machine=machine(), quick=args.quick, settings=copy.deepcopy(s), class_defaults=class_defaults(),
                wall_s=wall, new_runs=n_new, reused_runs=len(reused), missing_runs=missing or [],
                invocations=invocations,
                jobs_s={name: {"seconds": round(r["seconds"], 1), "reused": name in reused,
                               "timings": r["timings"]} for name, r in sorted(records.items())},
                date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"))
    meta["figures"] = figures(out, records, results, experiments)
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    text = write_markdown(out, meta, results)
    print(text)
    return {"meta": meta, "results": results, "out": str(out)}


if __name__ == "__main__":
    main()
