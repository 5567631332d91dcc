"""Train MPC-CDCEM on Point-Goal level 1, watch it in TensorBoard, evaluate return and cost.

    python examples/mpc_cdcem_point_goal.py --timesteps 50000
    tensorboard --logdir runs/point_goal       # rollout/ep_cost_mean, eval/mean_cost, planner/..., train/...

The env runs in "coordinates" mode (robot-frame goal and hazard positions), so the planner uses the exact
reward and cost (``torch_reward`` / ``torch_cost``) and learns only the dynamics. The same run through rl-zoo3:

    python -m sb3_cdcem.train --algo mpc_cdcem --env SafePointGoal1-v0 -tb runs/point_goal -f logs
"""

from __future__ import annotations

import argparse
import os

from sb3_cdcem import MPCCDCEM
from sb3_cdcem.common.callbacks import CostEvalCallback
from sb3_cdcem.common.env_util import make_cost_vec_env
from sb3_cdcem.common.evaluation import evaluate_with_cost


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=None,
                        help="training steps (default: 50,000; 200 with --quick)")
    parser.add_argument("--episode-steps", type=int, default=1000, help="Point-Goal episode length")
    parser.add_argument("--quick", action="store_true",
                        help="smoke test: a tiny planner and 200 steps (too short to show the method)")
    parser.add_argument("--logdir", default="runs/point_goal")
    args = parser.parse_args()
    if args.timesteps is None:
        args.timesteps = 200 if args.quick else 50_000
    env_kwargs = {"obs_mode": "coordinates", "max_episode_steps": args.episode_steps}
    env = make_cost_vec_env("SafePointGoal1-v0", n_envs=1, seed=0, env_kwargs=env_kwargs, monitor_dir=args.logdir)
    start = min(10_000, max(50, args.timesteps // 5))
    kwargs = dict(learning_starts=start, update_interval=min(1200, start), horizon=24, latent_horizon=4)
    if args.quick:
        kwargs.update(n_samples=32, n_elites=4, n_iterations=2, horizon=5, ensemble_size=2, n_model_elites=1,
                      dynamics_epochs=2, decoder_gradient_steps=1, decoder_n_samples=16, decoder_n_elites=4)
    model = MPCCDCEM("MlpPolicy", env, tensorboard_log=args.logdir, seed=0, verbose=1, **kwargs)
    eval_env = make_cost_vec_env("SafePointGoal1-v0", n_envs=1, seed=1, env_kwargs=env_kwargs)
    callback = CostEvalCallback(eval_env, cost_limit=25.0, eval_freq=max(args.timesteps // 5, 1), n_eval_episodes=1,
                                best_model_save_path=args.logdir)
    model.learn(args.timesteps, callback=callback, tb_log_name="MPCCDCEM")
    model.save(os.path.join(args.logdir, "mpc_cdcem_point_goal1"))
    model = MPCCDCEM.load(os.path.join(args.logdir, "mpc_cdcem_point_goal1"), env=eval_env)
    rewards, costs, _ = evaluate_with_cost(model, eval_env, n_eval_episodes=1 if args.quick else 3)
    print(f"MPC-CDCEM on SafePointGoal1-v0: return {rewards.mean():.2f}, episodic cost {costs.mean():.2f}; "
          f"violations while training: {model.total_violations}")
    if args.quick:
        print(f"Quick mode: a smoke test ({args.timesteps} steps, a tiny planner). That is far too short to learn "
              "Point-Goal: the numbers above say nothing about the method. The paper's comparison takes 5,000 to "
              "20,000 steps at a plan per step (hours on a laptop CPU): see benchmarks/reproduce_point_goal.py.")


if __name__ == "__main__":
    main()
