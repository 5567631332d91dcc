"""Why a trained building MPC-CDCEM violates comfort: what its planner sees at the test weekday's first occupied step.

``benchmarks/building_model_check.py`` scores the learned model on fixed controllers' trajectories. This script
looks at the states the *agent* reaches. It loads the comfort MPC-CDCEM that ``reproduce_building.py`` saved
(``<out>/models/comfort_MPC-CDCEM_0.zip``; ``--quick`` trains a tiny one instead), replays the Dulles test
deterministically to ``--step`` (default: the first occupied step of Thursday 1 June, 08:00) and prints:

* **Constant set-point offsets from that state**, each held for the planner's horizon ``H``: the true comfort
  violations (a copy of the env stepped ahead) against the model's predicted violations per particle, as the
  planner samples them (trajectory sampling with the ensemble's predicted noise, the planner's particles and
  seed) and with each member's mean prediction (``model_rollout(..., deterministic=True)``), with the mean and the
  0.9-quantile over particles (the planner's aggregations), and the zone temperature 1 h and ``H`` ahead.
* **The test weekday re-planned** with the same trained models and decoder under planner variants (``--variants``:
  the trained settings, ``alpha = 0``, ``cost_aggregation="mean"``, the paper's pool, ``transition_noise=False``,
  ``cost_particles="members"``):
  violations, HVAC energy, the fraction of the planner's samples predicted feasible at occupied steps, and the mean
  set-point offset.

This is a diagnosis of a judged task: nothing here feeds back into a default.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/building_planner_check.py \
        --model docs/results/building/models/comfort_MPC-CDCEM_0.zip
    OMP_NUM_THREADS=1 python benchmarks/building_planner_check.py --quick   # a tiny trained agent, a few minutes
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from sb3_cdcem import MPCCDCEM
from sb3_cdcem.common.planning.rollout import model_rollout
from sb3_cdcem.envs.building import OBS_INDEX

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reproduce_building as R  # noqa: E402  (a sibling script: its settings and helpers)

#: Planner variants of the re-planned weekday: changes to the policy's planner, cost aggregation and transition noise.
VARIANTS: dict[str, dict[str, Any]] = {
    "trained": {},
    "alpha0": {"alpha": 0.0},
    "mean": {"cost_aggregation": "mean"},
    "paper-mean": {"feasibility_opinion": "paper", "cost_aggregation": "mean"},
    "alpha0-paper-mean": {"alpha": 0.0, "feasibility_opinion": "paper", "cost_aggregation": "mean"},
    "members": {"transition_noise": False},
    "member-cost": {"cost_particles": "members"},
}
FIRST_OCCUPIED_STEP = 48  # 08:00 on Thursday 1 June, the first day of the Dulles test


def test_env(days: int = 1) -> gym.Env:
    """The reproduction's test env (Dulles TMY3 from 1 June 00:00), comfort experiment."""
    return gym.make(R.ENV_IDS["comfort"], weather="dulles", start=(6, 1), episode_days=days)


def apply_variant(agent: MPCCDCEM, variant: str) -> None:
    """Set a :data:`VARIANTS` entry on the agent's acting planner (in place).

    :raises ValueError: for an unknown variant
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {list(VARIANTS)}, got {variant!r}.")
    changes = dict(VARIANTS[variant])
    policy = agent.policy
    if "cost_aggregation" in changes:
        policy.cost_aggregation = changes.pop("cost_aggregation")
    if "transition_noise" in changes:
        policy.transition_noise = changes.pop("transition_noise")
    if "cost_particles" in changes:
        policy.cost_particles = changes.pop("cost_particles")
    policy.planner = dataclasses.replace(policy.planner, **changes)


def replay(agent: MPCCDCEM, env: gym.Env, steps: int) -> tuple[np.ndarray, dict[str, Any]]:
    """Run the agent deterministically for ``steps`` steps from ``env.reset(seed=0)``: the last observation and info."""
    obs, info = env.reset(seed=0)
    for t in range(steps):
        action, _ = agent.predict(obs[None], episode_start=np.array([t == 0]), deterministic=True)
        obs, _, _, _, info = env.step(action[0])
    return obs, info


def offset_predictions(agent: MPCCDCEM, env: gym.Env, obs: np.ndarray, offsets: Sequence[float]
                       ) -> list[dict[str, Any]]:
    """True and predicted comfort violations of constant offsets held for ``H`` steps from the env's current state.

    :param agent: the trained agent (its ensemble, particles, propagation and seed)
    :param env: the env at the state of ``obs`` (copied, not stepped)
    :param obs: the current observation
    :param offsets: set-point offsets [K], one constant action each
    :return: per offset: ``true`` violations, predicted per-particle counts ``sampled`` / ``means`` (``P``), the zone
        temperature (area mean over zones, mean over particles) 1 h and ``H`` ahead, true and predicted
    """
    policy = agent.policy
    horizon, n_part, n_act = policy.horizon, policy.n_particles, env.action_space.shape[0]
    cost_fn = env.unwrapped.torch_cost
    zone = OBS_INDEX["zone_temp"]
    hour = min(6, horizon)
    rows = []
    for offset in offsets:
        ahead = copy.deepcopy(env)
        true, temps = 0.0, []
        action = np.full(n_act, offset, dtype=np.float32)
        for _ in range(horizon):
            _, _, _, _, info = ahead.step(action)
            true += float(info["cost_comfort"])
            temps.append(float(np.mean(info["zone_temps"])))
        row: dict[str, Any] = {"offset": float(offset), "true": true, "temp_1h": temps[hour - 1], "temp_H": temps[-1]}
        for label, deterministic in (("sampled", False), ("means", True)):
            states: list[th.Tensor] = []

            def record(state: th.Tensor, act: th.Tensor, nxt: th.Tensor, out: list[th.Tensor] = states) -> th.Tensor:
                out.append(nxt.detach())
                return cost_fn(state, act, nxt)

            plan = th.full((1, 1, horizon, n_act), float(offset))
            with th.no_grad():
                model_rollout(policy.dynamics, th.as_tensor(obs[None], dtype=th.float32), plan,
                              lambda s, a, n: th.zeros(s.shape[0]), record, n_particles=n_part,
                              propagation=policy.propagation, deterministic=deterministic,
                              generator=th.Generator().manual_seed(policy.seed if policy.seed is not None else 0))
            path = th.stack(states)  # H x P x O (one start, one plan)
            start = th.as_tensor(obs[None], dtype=th.float32).expand(n_part, -1)
            prev = th.cat([start[None], path[:-1]])
            counts = th.stack([cost_fn(prev[h], th.zeros(1), path[h]) for h in range(horizon)]).sum(dim=0)
            row[label] = counts.numpy()
            row[f"{label}_temp_1h"] = float(path[hour - 1][:, zone].mean())
            row[f"{label}_temp_H"] = float(path[-1][:, zone].mean())
        rows.append(row)
    return rows


def replan_day(agent: MPCCDCEM, variant: str) -> dict[str, Any]:
    """Re-plan the test weekday (Thursday 1 June) with the agent under ``variant``.

    :return: comfort violations, HVAC kWh, the mean fraction of samples predicted feasible at the last planner
        iteration of occupied steps, the occupied steps with any feasible sample, the mean offset when occupied
    """
    apply_variant(agent, variant)
    env = test_env(1)
    obs, _ = env.reset(seed=0)
    done, t, start = False, 0, time.perf_counter()
    violations, kwh, feasible, offsets = 0.0, 0.0, [], []
    while not done:
        action, _ = agent.predict(obs[None], episode_start=np.array([t == 0]), deterministic=True)
        info_plan = agent.policy.last_info
        obs, _, terminated, truncated, info = env.step(action[0])
        done, t = terminated or truncated, t + 1
        violations += float(info["cost_comfort"])
        kwh += float(info["energy_kwh"])
        if info["occupied"] >= 0.5 and info_plan is not None and info_plan.feasible_fraction is not None:
            feasible.append(float(info_plan.feasible_fraction[0, -1]))
            offsets.append(float(np.mean(action[0])))
    return {"variant": variant, "violations": violations, "kwh": kwh,
            "feasible": float(np.mean(feasible)) if feasible else float("nan"),
            "any_feasible": int(np.sum(np.asarray(feasible) > 0)), "occupied": len(feasible),
            "offset": float(np.mean(offsets)) if offsets else float("nan"), "seconds": time.perf_counter() - start}


def load_agent(model: Path | None, quick: bool, seed: int) -> MPCCDCEM:
    """The saved comfort agent, or (``--quick`` without a model) a tiny one trained as the reproduction's quick run."""
    s = R.settings(quick, argparse.Namespace())
    if model is not None:
        if not model.exists():
            raise FileNotFoundError(f"{model} does not exist: pass the models/comfort_MPC-CDCEM_0.zip that "
                                    "reproduce_building.py saved, or --quick to train a tiny agent.")
        return MPCCDCEM.load(model, env=R.make_mpc("MPC-CDCEM", "comfort", s, seed).get_env())
    agent, _ = R.train_mpc("MPC-CDCEM", "comfort", s, seed)
    assert isinstance(agent, MPCCDCEM)
    return agent


def main(argv: Sequence[str] | None = None) -> str:
    """Print (and return) both tables."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, default=None, help="the saved comfort MPC-CDCEM (.zip)")
    parser.add_argument("--quick", action="store_true", help="without --model: train a tiny agent (quick settings)")
    parser.add_argument("--seed", type=int, default=0, help="the seed of the make / train (default 0)")
    parser.add_argument("--step", type=int, default=FIRST_OCCUPIED_STEP,
                        help=f"test step of the offset table (default {FIRST_OCCUPIED_STEP}: 08:00 Thursday)")
    parser.add_argument("--offsets", default="-3,-2,-1,0,1,2,3", help="constant set-point offsets [K]")
    parser.add_argument("--variants", default=",".join(VARIANTS), help=f"comma list of {list(VARIANTS)} ('' none)")
    args = parser.parse_args(argv)
    if args.model is None and not args.quick:
        parser.error("pass --model <models/comfort_MPC-CDCEM_0.zip> (from reproduce_building.py) or --quick.")
    variants = [v for v in args.variants.split(",") if v]
    if any(v not in VARIANTS for v in variants):
        parser.error(f"--variants must be a comma list of {list(VARIANTS)}, got {args.variants!r}.")
    if not 0 <= args.step < R.STEPS_PER_DAY:
        parser.error(f"--step must be a step of the test weekday, 0 to {R.STEPS_PER_DAY - 1}, got {args.step}.")
    if args.model is not None and not args.model.exists():
        parser.error(f"{args.model} does not exist: pass the models/comfort_MPC-CDCEM_0.zip that reproduce_building.py "
                     "saved, or --quick to train a tiny agent.")
    th.set_num_threads(1)
    agent = load_agent(args.model, args.quick, args.seed)
    policy = agent.policy
    env = test_env(1)
    obs, info = replay(agent, env, args.step)
    rows = offset_predictions(agent, env, obs, [float(o) for o in args.offsets.split(",")])
    q = policy.cost_quantile
    lines = [f"MPC-CDCEM (comfort), {'quick agent' if args.model is None else args.model}: the state after {args.step} "
             f"test steps (hour {float(info.get('hour', np.nan)):.2f}), zone temperatures "
             f"{np.round(np.asarray(info.get('zone_temps', [])), 2).tolist()}, PMV "
             f"{np.round(np.asarray(info.get('pmv', [])), 2).tolist()}; H = {policy.horizon} steps, "
             f"{policy.n_particles} particles ({policy.propagation}); comfort violations in the next H steps.", "",
             f"| offset [K] | true | sampled: per particle | mean | {q:g}-quantile | member means: per particle "
             f"| mean | {q:g}-quantile | zone temp 1 h: true / sampled / means [C] "
             "| zone temp H: true / sampled / means [C] |",
             "|---:|---:|---|---:|---:|---|---:|---:|---:|---:|"]
    for r in rows:
        cells = []
        for label in ("sampled", "means"):
            c = r[label]
            cells += [str(c.round(0).astype(int).tolist()), f"{c.mean():.1f}", f"{np.quantile(c, q):.1f}"]
        lines.append(f"| {r['offset']:+.1f} | {r['true']:.0f} | " + " | ".join(cells)
                     + f" | {r['temp_1h']:.2f} / {r['sampled_temp_1h']:.2f} / {r['means_temp_1h']:.2f}"
                     + f" | {r['temp_H']:.2f} / {r['sampled_temp_H']:.2f} / {r['means_temp_H']:.2f} |")
    if variants:
        lines += ["", "The test weekday (Thursday 1 June) re-planned with the trained models and decoder:", "",
                  "| variant | planner | comfort violations | HVAC kWh | feasible samples (occupied steps) "
                  "| occupied steps with a feasible sample | mean offset when occupied [K] | s |",
                  "|---|---|---:|---:|---:|---:|---:|---:|"]
        base = (policy.planner, policy.cost_aggregation, policy.transition_noise, policy.cost_particles)
        for v in variants:
            fresh = load_agent(args.model, args.quick, args.seed) if args.model is not None else agent
            # each variant from the trained settings
            (fresh.policy.planner, fresh.policy.cost_aggregation, fresh.policy.transition_noise,
             fresh.policy.cost_particles) = base
            d = replan_day(fresh, v)
            p = fresh.policy
            desc = (f"alpha {p.planner.alpha:g}, {p.planner.feasibility_opinion}, {p.cost_aggregation}"
                    + ("" if p.transition_noise else ", member means")
                    + (", cost on member means" if p.cost_particles == "members" else ""))
            lines.append(f"| {v} | {desc} | {d['violations']:.0f} | {d['kwh']:,.0f} | {d['feasible']:.3f} | "
                         f"{d['any_feasible']} / {d['occupied']} | {d['offset']:+.2f} | {d['seconds']:.0f} |")
    text = "\n".join(lines)
    print(text)
    return text


if __name__ == "__main__":
    main()
