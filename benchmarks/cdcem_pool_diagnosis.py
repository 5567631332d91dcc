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

It reads the planner's public diagnostics (``CEMInfo.feasibility_active``, ``reward_overlap``,
``reward_elite_value`` of ``policy.last_info``); ``--opinions paper,ranked`` compares the paper's feasibility
opinion with the soft CCE ranking (``CEMConfig.feasibility_opinion``).

Usage::

    OMP_NUM_THREADS=1 python benchmarks/cdcem_pool_diagnosis.py --alphas 0.3,0.6 --steps 5000 --seed 0
    OMP_NUM_THREADS=1 python benchmarks/cdcem_pool_diagnosis.py --alphas 0.3 --opinions paper,ranked
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from sb3_cdcem import MPCCDCEM
from sb3_cdcem.common.planning.cem import CEMConfig, CEMInfo

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reproduce_point_goal as R  # noqa: E402  (a sibling script: its settings and helpers)


class PoolRecorder(BaseCallback):
    """Records the opinion pool of every acting plan from the planner's public diagnostics (:class:`CEMInfo`).

    ``MPCPolicy.act`` keeps the :class:`CEMInfo` of its last plan in ``policy.last_info``; a new object is
    a new plan (random steps before ``learning_starts`` and the decoder's training plans leave it alone).
    Per planner iteration and batch row: whether the feasibility opinion spoke (``feasibility_active``), the
    overlap of the pooled weights with the reward opinion (``reward_overlap``), and the planned return of the
    refit as a fraction of the reward opinion's own, ``(elite_value - mean_value) / (reward_elite_value -
    mean_value)`` (the same ratio in z-score units, since z-scoring is affine).
    """

    def __init__(self) -> None:
        super().__init__()
        self.active: list[bool] = []
        self.overlap: list[float] = []
        self.pull: list[float] = []
        self.feasible: list[float] = []
        self._seen: CEMInfo | None = None

    def _on_step(self) -> bool:
        info = getattr(self.model.policy, "last_info", None)
        if info is None or info is self._seen:
            return True
        self._seen = info
        if info.feasibility_active is None or info.reward_overlap is None or info.reward_elite_value is None:
            return True  # no constraint in this planner
        assert info.feasible_fraction is not None
        own = (info.reward_elite_value - info.mean_value).clamp_min(1e-12)
        self.active.extend(info.feasibility_active.bool().flatten().tolist())
        self.overlap.extend(info.reward_overlap.flatten().tolist())
        self.pull.extend(((info.elite_value - info.mean_value) / own).flatten().tolist())
        self.feasible.extend(info.feasible_fraction.flatten().tolist())
        return True


def planner_config(kwargs: dict[str, Any], **changes: Any) -> CEMConfig:
    """The acting planner of ``MPCCDCEM(**kwargs)`` with ``changes`` (CEMConfig's defaults are MPCCDCEM's)."""
    names = {f.name for f in dataclasses.fields(CEMConfig)}
    return CEMConfig(**{**{k: v for k, v in kwargs.items() if k in names}, **changes})


def run(alpha: float, seed: int, steps: int, opinion: str = "paper") -> dict[str, Any]:
    """One MPC-CDCEM run with the pool recorded; returns its summary row."""
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_cdcem.envs.wrappers import ActionRepeat

    env = make_vec_env(R.ENV_ID, n_envs=1, seed=seed, env_kwargs={"obs_mode": "coordinates"},
                       wrapper_class=ActionRepeat, wrapper_kwargs={"repeat": R.ACTION_REPEAT})
    kwargs = {**R.MB_COMMON, **R.MB_ALGOS["MPC-CDCEM"][1], "alpha": alpha}
    # The feasibility opinion reaches the acting planner through policy_kwargs, and the decoder's planner
    # (used only in train()) through its public attribute.
    planner = planner_config(kwargs, feasibility_opinion=opinion)
    model = MPCCDCEM("MlpPolicy", env, seed=seed, policy_kwargs={"planner": planner}, **kwargs)
    model.decoder_planner = dataclasses.replace(model.decoder_planner, feasibility_opinion=opinion)
    recorder = PoolRecorder()
    episodes = R.EpisodeRecorder(steps, R.ACTION_REPEAT)
    model.learn(steps // R.ACTION_REPEAT, callback=CallbackList([episodes, recorder]))
    active = np.array(recorder.active, dtype=bool)
    overlap, pull = np.array(recorder.overlap), np.array(recorder.pull)
    feasible = np.array(recorder.feasible)
    final = np.array(episodes.episodes[-3:]) if episodes.episodes else np.full((1, 3), np.nan)
    return {
        "alpha": alpha, "opinion": opinion, "seed": seed, "iterations": len(active),
        "active": float(active.mean()) if len(active) else float("nan"),
        "overlap_active": float(overlap[active].mean()) if active.any() else float("nan"),
        "pull_active": float(pull[active].mean()) if active.any() else float("nan"),
        "overlap_all": float(overlap.mean()) if len(overlap) else float("nan"),
        "feasible_active": float(feasible[active].mean()) if active.any() else 1.0,
        "violations": episodes.violations_in_window, "final_return": float(final[:, 1].mean()),
        "final_cost": float(final[:, 2].mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--alphas", default="0.3,0.6")
    parser.add_argument("--opinions", default="paper",
                        help="comma-separated feasibility opinions of the planner: paper, ranked")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=5000, help="environment steps per run")
    args = parser.parse_args()
    rows = [run(float(a), args.seed, args.steps, o) for o in args.opinions.split(",") for a in args.alphas.split(",")]
    print(f"\nMPC-CDCEM on SafePointGoal1-v0, seed {args.seed}, {args.steps} env steps; planning iterations of "
          "predict only (1,000 random env steps first)\n")
    print("| feasibility opinion | alpha | planning iterations | feasibility opinion active "
          "| feasible samples when active | overlap with the reward opinion: when active | overall "
          "| planned return of the refit when active (reward opinion = 1) | violations | final return "
          "| final cost |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['opinion']} | {r['alpha']:.1f} | {r['iterations']} | {100 * r['active']:.1f} % "
              f"| {100 * r['feasible_active']:.1f} % | {r['overlap_active']:.2f} | {r['overlap_all']:.2f} "
              f"| {r['pull_active']:.2f} | {r['violations']} | {r['final_return']:.1f} | {r['final_cost']:.1f} |")


if __name__ == "__main__":
    main()
