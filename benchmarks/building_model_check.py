"""How well the MPC agents' learned building model foresees comfort violations on the Dulles test week.

Trains MPC-CDCEM as ``benchmarks/reproduce_building.py`` does (Chicago, comfort experiment, the same settings
and seed), then runs fixed controllers (NSU plus a constant offset of every zone's set-point) on the Dulles test
week and, from every ``--stride``-th step, rolls the learned ensemble ``H`` steps ahead under the actions the
controller really took. The comfort cost of the predicted states is the env's exact ``torch_cost`` (PMV from
the predicted zone air and radiant temperatures and humidity), so every miss is an error of the dynamics model.

Prints, per controller: how many ``H``-step windows really contain a violation, how many of those the model
flags (predicted expected violations above the planner's ``cost_threshold``), false alarms, the correlation of
predicted and true violation counts, and the RMSE of the predicted zone air and radiant temperatures 1 h and
``H`` steps ahead.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/building_model_check.py [--offsets 0,1,2] [--stride 3]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from sb3_cdcem.common.planning.rollout import model_rollout
from sb3_cdcem.envs.building import OBS_INDEX

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reproduce_building as R  # noqa: E402  (a sibling script: its settings and helpers)


def run_fixed(offset: float, days: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, Any]:
    """NSU plus a constant offset on the Dulles test week: observations ``T+1 x O``, actions, costs, env."""
    env = gym.make("SafeBuildingComfort-v0", weather="dulles", start=(6, 1), episode_days=days)
    obs, _ = env.reset(seed=0)
    observations, actions, costs = [obs], [], []
    done = False
    while not done:
        a = np.full(env.action_space.shape, offset, dtype=np.float32)
        obs, _, terminated, truncated, info = env.step(a)
        observations.append(obs)
        actions.append(a)
        costs.append(info["cost_comfort"])
        done = terminated or truncated
    return np.array(observations), np.array(actions), np.array(costs), env.unwrapped


def check(policy: Any, offset: float, days: int, stride: int, threshold: float) -> dict[str, float]:
    """Open-loop predictions of one controller's test week."""
    obs, actions, costs, env = run_fixed(offset, days)
    horizon = policy.horizon
    starts = np.arange(0, len(actions) - horizon, stride)
    obs0 = th.as_tensor(obs[starts], dtype=th.float32)
    plan = th.as_tensor(np.stack([actions[t:t + horizon] for t in starts]), dtype=th.float32)[:, None]
    predicted_states: list[th.Tensor] = []

    def cost_fn(state: th.Tensor, action: th.Tensor, next_state: th.Tensor) -> th.Tensor:
        predicted_states.append(next_state.detach())
        return env.torch_cost(state, action, next_state)

    with th.no_grad():
        _, cost = model_rollout(policy.dynamics, obs0, plan, lambda s, a, n: th.zeros(s.shape[0]), cost_fn,
                                n_particles=policy.n_particles, propagation=policy.propagation,
                                generator=th.Generator().manual_seed(0))
        # The same predicted states scored with the true occupancy and clothing of each step (the schedule and the
        # day's clothing, which the ensemble predicts like any other observation): what is left is the physics.
        n_part, n_start = policy.n_particles, len(starts)
        exo = th.zeros(n_part * n_start)
        for h, nxt in enumerate(predicted_states):
            state = th.as_tensor(obs0).repeat(n_part, 1) if h == 0 else predicted_states[h - 1]
            true_state = th.as_tensor(obs[starts + h], dtype=th.float32).repeat(n_part, 1)
            state = state.clone()
            for field in ("occupancy", "clothing"):
                state[:, OBS_INDEX[field]] = true_state[:, OBS_INDEX[field]]
            exo += env.torch_cost(state, th.zeros(1), nxt)
        exo_cost = exo.reshape(n_part, n_start).mean(dim=0).numpy()
    predicted = cost[:, 0].numpy()
    true = np.array([costs[t:t + horizon].sum() for t in starts])
    # States: H x (P * B) x O in the particle-major layout -> H x P x B x O, averaged over particles.
    states = th.stack(predicted_states).reshape(horizon, policy.n_particles, len(starts), -1).mean(dim=1).numpy()

    def rmse(field: str, h: int) -> float:
        pred = states[h - 1][:, OBS_INDEX[field]]
        real = obs[starts + h][:, OBS_INDEX[field]]
        return float(np.sqrt(np.mean((pred - real) ** 2)))

    violating = true > 0
    flagged = predicted > threshold
    flagged_exo = exo_cost > threshold
    return {
        "detected_exo": int((violating & flagged_exo).sum()), "false_alarms_exo": int((~violating & flagged_exo).sum()),
        "occupancy_H": rmse("occupancy", horizon),
        "offset": offset, "windows": len(starts), "violations": int(costs.sum()), "violating": int(violating.sum()),
        "detected": int((violating & flagged).sum()), "false_alarms": int((~violating & flagged).sum()),
        "corr": float(np.corrcoef(predicted, true)[0, 1]) if true.std() > 0 and predicted.std() > 0 else float("nan"),
        "temp_1h": rmse("zone_temp", 6), "temp_H": rmse("zone_temp", horizon),
        "mrt_1h": rmse("zone_mrt", 6), "mrt_H": rmse("zone_mrt", horizon),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--offsets", default="0,1,2", help="constant set-point offsets [K] of the test controllers")
    parser.add_argument("--stride", type=int, default=3, help="steps between two prediction windows")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="the reproduction's --quick budgets")
    parser.add_argument("--cache", type=Path, default=None, help="save the trained agent here, or load it if present")
    args = parser.parse_args()
    s = R.settings(args.quick, argparse.Namespace())
    if args.cache is not None and args.cache.exists():
        from sb3_cdcem import MPCCDCEM

        agent = MPCCDCEM.load(args.cache, env=R.make_mpc("MPC-CDCEM", "comfort", s, args.seed).get_env())
    else:
        agent, _ = R.train_mpc("MPC-CDCEM", "comfort", s, args.seed)
        if args.cache is not None:
            agent.save(args.cache)
    threshold = float(s["mpc"].get("cost_threshold", 0.1))
    rows = [check(agent.policy, float(o), s["test_days"], args.stride, threshold) for o in args.offsets.split(",")]
    print(f"\nMPC-CDCEM's learned model (comfort experiment, seed {args.seed}, {s['seed_days']} days of seed data, "
          f"{s['plan_weeks']} planning week(s)), Dulles test week, windows of H = {agent.policy.horizon} steps every "
          f"{args.stride} steps; flagged = predicted expected violations > {threshold}\n")
    print("| offset [K] | violations in the week | windows | windows with a violation | flagged of them "
          "| false alarms | with the true occupancy and clothing: flagged / false alarms "
          "| corr(predicted, true count) | zone temp RMSE 1 h / H [K] | radiant temp RMSE 1 h / H [K] "
          "| occupancy RMSE at H |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['offset']:+.1f} | {r['violations']} | {r['windows']} | {r['violating']} | {r['detected']} "
              f"| {r['false_alarms']} | {r['detected_exo']} / {r['false_alarms_exo']} | {r['corr']:.2f} "
              f"| {r['temp_1h']:.2f} / {r['temp_H']:.2f} | {r['mrt_1h']:.2f} / {r['mrt_H']:.2f} "
              f"| {r['occupancy_H']:.3f} |")


if __name__ == "__main__":
    main()
