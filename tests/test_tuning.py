"""Constrained tuning: each trial carries its cost constraint for optuna's samplers; the pruner sees returns."""

from __future__ import annotations

import optuna
import pytest
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_cdcem import PPOLagrangian
from sb3_cdcem.common.evaluation import INFEASIBLE_OFFSET
from sb3_cdcem.envs.hazard_point import HazardPointEnv
from sb3_cdcem.zoo.callbacks import CostTrialEvalCallback


@pytest.mark.parametrize("cost_limit", [0.0, 1e6])
def test_trial_evaluation_sets_the_constraint_and_reports_the_return(cost_limit: float) -> None:
    env = DummyVecEnv([lambda: Monitor(HazardPointEnv())])
    model = PPOLagrangian("MlpPolicy", env, n_steps=64, batch_size=32, seed=0, cost_limit=cost_limit)
    model.set_logger(configure(None, []))
    study = optuna.create_study(direction="maximize", pruner=optuna.pruners.NopPruner())
    trial = study.ask()
    trial.set_user_attr("cost_limit", cost_limit)
    # The start is 1.5 from the goal with a hazard disc between: a random policy's episodes cost > 0.
    callback = CostTrialEvalCallback(DummyVecEnv([lambda: Monitor(HazardPointEnv())]), trial, n_eval_episodes=2,
                                     eval_freq=1, deterministic=False)
    callback.init_callback(model)
    assert callback.on_step()
    study.tell(trial, callback.last_score)
    frozen = study.trials[0]
    assert frozen.intermediate_values[1] == pytest.approx(callback.last_mean_reward)
    assert frozen.intermediate_values[1] > -INFEASIBLE_OFFSET / 2  # never the infeasible offset
    assert frozen.constraints == {"cost": pytest.approx(callback.last_mean_cost - cost_limit)}
    feasible = callback.last_mean_cost <= cost_limit
    assert frozen.user_attrs["feasible"] is feasible
    assert (frozen.user_attrs["constrained_score"] < -INFEASIBLE_OFFSET / 2) is not feasible
