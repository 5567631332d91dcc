"""Compare MPC-CDCEM with MPC-CEM, PPO-Lagrangian and CPO on SafeHazardPoint-v0, then plot the curves.

    python examples/compare_hazard_point.py --timesteps 3000
    tensorboard --logdir runs/compare          # live curves (rollout/ep_cost_mean, eval/mean_cost, ...)

The model-based agents learn in a few thousand steps; the on-policy baselines need far more
(try --onpolicy-timesteps 200000). Writes runs/compare/curves.png.
"""

from __future__ import annotations

import argparse
import os

from sb3_cdcem import CPO, MPCCDCEM, MPCCEM, PPOLagrangian
from sb3_cdcem.common.callbacks import CostEvalCallback
from sb3_cdcem.common.env_util import make_cost_vec_env
from sb3_cdcem.common.evaluation import evaluate_with_cost
from sb3_cdcem.plot import aggregate, find_runs, plot_curves

ENV_ID = "SafeHazardPoint-v0"
COST_LIMIT = 2.0  # budget on the episodic cost (100-step episodes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=None,
                        help="training steps (default: 3000; 300 with --quick)")
    parser.add_argument("--onpolicy-timesteps", type=int, default=None, help="default: --timesteps")
    parser.add_argument("--logdir", default="runs/compare")
    parser.add_argument("--quick", action="store_true",
                        help="smoke test: a tiny planner, 300 steps and one evaluation (too short to show the method)")
    args = parser.parse_args()
    steps = args.timesteps if args.timesteps is not None else (300 if args.quick else 3000)
    start = max(50, min(200, steps // 3))
    mpc = dict(learning_starts=start, update_interval=start, n_samples=200, n_elites=20, horizon=15,
               dynamics_epochs=20)
    if args.quick:
        mpc.update(n_samples=32, n_elites=4, n_iterations=2, horizon=5, ensemble_size=2, n_model_elites=1,
                   dynamics_epochs=2, decoder_gradient_steps=1, decoder_n_samples=16, decoder_n_elites=4)
    agents = {
        "MPCCDCEM": lambda env: MPCCDCEM("MlpPolicy", env, **mpc),
        "MPCCEM": lambda env: MPCCEM("MlpPolicy", env, **{k: v for k, v in mpc.items() if "decoder" not in k}),
        "PPOLagrangian": lambda env: PPOLagrangian("MlpPolicy", env, cost_limit=COST_LIMIT, n_steps=256, batch_size=64),
        "CPO": lambda env: CPO("MlpPolicy", env, cost_limit=COST_LIMIT, n_steps=256, batch_size=64),
    }
    run_dirs = {}
    for name, build in agents.items():
        env = make_cost_vec_env(ENV_ID, n_envs=1, seed=0)
        model = build(env)
        model.tensorboard_log = args.logdir
        budget = steps if name.startswith("MPC") else (args.onpolicy_timesteps or steps)
        callback = CostEvalCallback(make_cost_vec_env(ENV_ID, n_envs=1, seed=1), cost_limit=COST_LIMIT,
                                    eval_freq=budget if args.quick else max(budget // 3, 1), n_eval_episodes=1,
                                    verbose=0)
        model.learn(budget, callback=callback, tb_log_name=name, log_interval=1)
        run_dirs[name] = model.logger.dir
        episodes = 1 if args.quick else 3
        rewards, costs, _ = evaluate_with_cost(model, make_cost_vec_env(ENV_ID, n_envs=1, seed=2), episodes)
        print(f"{name:14s} steps {budget:7d}  return {rewards.mean():7.3f}  episodic cost {costs.mean():6.2f}")
    curves = aggregate([run for name, path in run_dirs.items() for run in find_runs(f"{name}={path}")])
    print("wrote", plot_curves(curves, os.path.join(args.logdir, "curves.png"), cost_limit=COST_LIMIT))
    if args.quick:
        print(f"Quick mode: a smoke test ({steps} steps, a tiny planner). That is far too short for any agent to "
              "learn the task, so the numbers above say nothing about the methods. Without --quick (3,000 steps, "
              "about 10 minutes on a 2-core CPU) MPC-CDCEM reaches the goal round the hazard that MPC-CEM drives "
              "through; python -m sb3_cdcem.demo shows the same in about a minute.")


if __name__ == "__main__":
    main()
