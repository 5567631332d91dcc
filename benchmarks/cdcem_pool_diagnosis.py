"""Where MPC-CDCEM's refit weight goes on Point-Goal: the opinion pool measured inside the planner.

MPC-CDCEM refits its sampling distribution with ``I = alpha I_reward + (1 - alpha) I_feasibility``
(the paper's Eq. 3). ``I_feasibility`` ranks the samples by predicted violation only, so whenever some
samples are infeasible it spreads its ``k`` units of weight over the feasible samples without regard to
their reward. This script trains MPC-CDCEM on ``SafePointGoal1-v0`` with the reproduction's settings
(``benchmarks/reproduce_point_goal.py``) and records, at every planning iteration of ``predict``
(not the decoder's training plans):

* how often some sample is predicted infeasible (so that the feasibility opinion speaks; when every sample
  is feasible or every sample equally infeasible it abstains and the pool is the reward opinion alone);
* how much of the refit follows the reward: the overlap ``sum_i min(I_i, I_reward_i) / k`` of the pooled
  weights with the reward opinion alone (1 when the feasibility opinion abstains or ``alpha = 1``), and the
  z-scored planned return of the refit, ``sum_i I_i z_i / k``, as a fraction of the reward opinion's own;
* the feasible fraction of the samples, and the run's violations and final return.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/cdcem_pool_diagnosis.py --alphas 0.3,0.6 --steps 5000 --seed 0
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from sb3_cdcem import MPCCDCEM
from sb3_cdcem.common.planning import cem

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reproduce_point_goal as R  # noqa: E402  (a sibling script: its settings and helpers)


class PoolRecorder:
    """Wraps :func:`sb3_cdcem.common.planning.cem.elite_weights` and records the pool of the planning calls."""

    def __init__(self) -> None:
        self.active: list[bool] = []
        self.overlap: list[float] = []
        self.pull: list[float] = []
        self.feasible: list[float] = []
        self._inner = cem.elite_weights

    def __call__(self, values: th.Tensor, constraints: th.Tensor | None, config: cem.CEMConfig) -> th.Tensor:
        weights = self._inner(values, constraints, config)
        if th.is_grad_enabled() or constraints is None:  # the decoder's training plans, or no constraint
            return weights
        with th.no_grad():
            k = config.n_elites
            z = cem._zscore(values)[0]
            i_reward = cem._select(z if config.normalize else values, k, config.kappa)
            violation = (constraints - config.cost_threshold).clamp_min(0.0)
            spread = violation.amax(dim=-1) - violation.amin(dim=-1)
            self.active.extend((spread > 0).tolist())
            self.overlap.extend((th.minimum(weights, i_reward).sum(dim=-1) / k).tolist())
            self.pull.extend(((weights * z).sum(dim=-1) / (i_reward * z).sum(dim=-1).clamp_min(1e-8)).tolist())
            self.feasible.extend((violation <= 0).to(values.dtype).mean(dim=-1).tolist())
        return weights


def run(alpha: float, seed: int, steps: int) -> dict[str, Any]:
    """One MPC-CDCEM run with the pool recorded; returns its summary row."""
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_cdcem.envs.wrappers import ActionRepeat

    env = make_vec_env(R.ENV_ID, n_envs=1, seed=seed, env_kwargs={"obs_mode": "coordinates"},
                       wrapper_class=ActionRepeat, wrapper_kwargs={"repeat": R.ACTION_REPEAT})
    kwargs = {**R.MB_COMMON, **R.MB_ALGOS["MPC-CDCEM"][1], "alpha": alpha}
    model = MPCCDCEM("MlpPolicy", env, seed=seed, **kwargs)
    recorder = PoolRecorder()
    episodes = R.EpisodeRecorder(steps, R.ACTION_REPEAT)
    cem.elite_weights = recorder  # type: ignore[assignment]
    try:
        model.learn(steps // R.ACTION_REPEAT, callback=episodes)
    finally:
        cem.elite_weights = recorder._inner
    active = np.array(recorder.active, dtype=bool)
    overlap, pull = np.array(recorder.overlap), np.array(recorder.pull)
    feasible = np.array(recorder.feasible)
    final = np.array(episodes.episodes[-3:])
    return {
        "alpha": alpha, "seed": seed, "iterations": len(active), "active": float(active.mean()),
        "overlap_active": float(overlap[active].mean()) if active.any() else float("nan"),
        "pull_active": float(pull[active].mean()) if active.any() else float("nan"),
        "overlap_all": float(overlap.mean()),
        "feasible_active": float(feasible[active].mean()) if active.any() else 1.0,
        "violations": episodes.violations_in_window, "final_return": float(final[:, 1].mean()),
        "final_cost": float(final[:, 2].mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--alphas", default="0.3,0.6")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=5000, help="environment steps per run")
    args = parser.parse_args()
    rows = [run(float(a), args.seed, args.steps) for a in args.alphas.split(",")]
    print(f"\nMPC-CDCEM on SafePointGoal1-v0, seed {args.seed}, {args.steps} env steps; planning iterations of "
          "predict only (1,000 random env steps first)\n")
    print("| alpha | planning iterations | feasibility opinion active | feasible samples when active "
          "| overlap with the reward opinion: when active | overall | planned return of the refit when active "
          "(reward opinion = 1) | violations | final return | final cost |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['alpha']:.1f} | {r['iterations']} | {100 * r['active']:.1f} % "
              f"| {100 * r['feasible_active']:.1f} % | {r['overlap_active']:.2f} | {r['overlap_all']:.2f} "
              f"| {r['pull_active']:.2f} | {r['violations']} | {r['final_return']:.1f} | {r['final_cost']:.1f} |")


if __name__ == "__main__":
    main()
