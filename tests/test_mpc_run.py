"""MPCCDCEM and MPCCEM learn end to end on the small task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from mpc_settings import TINY, TINY_CDCEM
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem import MPCCDCEM, MPCCEM

ALGOS = [(MPCCDCEM, TINY_CDCEM), (MPCCEM, TINY)]


@pytest.mark.parametrize("algo, kwargs", ALGOS, ids=["mpc_cdcem", "mpc_cem"])
@pytest.mark.parametrize("n_envs", [1, 2])
def test_learn_few_hundred_steps(algo, kwargs, n_envs: int, tmp_path) -> None:
    env = make_vec_env("SafeHazardPoint-v0", n_envs=n_envs, seed=0)
    model = algo("MlpPolicy", env, seed=0, tensorboard_log=str(tmp_path), **kwargs)
    model.learn(120, log_interval=1)
    assert model.num_timesteps >= 120
    assert model.replay_buffer.size() * n_envs >= 120
    assert model._n_updates >= 1
    stored_costs = model.replay_buffer.costs[: model.replay_buffer.size()]
    assert stored_costs.shape[1] == n_envs and np.isin(stored_costs, [0.0, 1.0]).all()
    obs = env.reset()
    actions, state = model.predict(obs, deterministic=True)
    assert actions.shape == (n_envs, 2) and np.all(np.abs(actions) <= 1.0)
    assert state is not None and state[0].shape[0] == n_envs


def test_env_functions_are_used_and_learned_models_skipped() -> None:
    model = MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", seed=0, **TINY_CDCEM)
    assert model.policy.reward_model is None and model.policy.cost_model is None
    learned = MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", seed=0, use_env_functions=False, **TINY_CDCEM)
    assert learned.policy.reward_model is not None and learned.policy.cost_model is not None
    learned.learn(100)
    assert learned._n_updates >= 1


def test_user_functions_take_priority() -> None:
    calls = {"reward": 0}

    def reward_fn(obs, action, next_obs):
        calls["reward"] += 1
        return -next_obs[..., 0].abs()

    model = MPCCEM("MlpPolicy", "SafeHazardPoint-v0", seed=0, reward_fn=reward_fn, **TINY)
    model.learn(60)
    assert calls["reward"] > 0


def test_callback_stops_learning() -> None:
    class StopAt(BaseCallback):
        def _on_step(self) -> bool:
            return self.num_timesteps < 25

    model = MPCCEM("MlpPolicy", "SafeHazardPoint-v0", seed=0, **TINY)
    model.learn(500, callback=StopAt())
    assert model.num_timesteps == 25


def test_deterministic_predict_repeats_and_warm_start_resets() -> None:
    model = MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", seed=3, **TINY_CDCEM)
    obs = np.array([[-1.0, 0.0, 0.0, 0.0]], dtype=np.float32)
    a1, s1 = model.predict(obs, state=None, episode_start=np.array([True]), deterministic=True)
    a2, _ = model.predict(obs, state=None, episode_start=np.array([True]), deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    # The same observation with the state of the previous plan warm-starts elsewhere than a reset.
    a3, _ = model.predict(obs, state=s1, episode_start=np.array([False]), deterministic=True)
    a4, _ = model.predict(obs, state=s1, episode_start=np.array([True]), deterministic=True)
    np.testing.assert_array_equal(a4, a1)
    assert a3.shape == a1.shape


def test_evaluate_policy_and_continue_training() -> None:
    env = gym.make("SafeHazardPoint-v0", max_episode_steps=30)
    model = MPCCEM("MlpPolicy", env, seed=0, **TINY)
    model.learn(60)
    mean, _ = evaluate_policy(model, model.get_env(), n_eval_episodes=1)
    assert np.isfinite(mean)
    steps = model.num_timesteps
    model.learn(40, reset_num_timesteps=False)
    assert model.num_timesteps == steps + 40


def test_learning_rate_schedule_reaches_decoder_optimizer() -> None:
    model = MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", seed=0, learning_rate=lambda p: 1e-3 * p, **TINY_CDCEM)
    model.learn(100)  # updates at 40 and 80 steps: progress remaining 0.2 at the last one
    lr = model.policy.decoder_optimizer.param_groups[0]["lr"]
    assert 0 < lr < 1e-3


def test_tensorboard_keys(tmp_path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    model = MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", seed=0, tensorboard_log=str(tmp_path),
                     use_env_functions=False, **TINY_CDCEM)
    model.learn(250, log_interval=1, tb_log_name="tb")
    run = next(tmp_path.glob("tb_*"))
    acc = EventAccumulator(str(run))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    for key in ("rollout/ep_rew_mean", "rollout/ep_cost_mean", "rollout/violations", "train/dynamics_loss",
                "train/dynamics_val_mse", "train/cost_model_accuracy", "train/decoder_objective",
                "planner/feasible_fraction", "time/plan_ms"):
        assert key in tags, (key, tags)


def test_train_decoder_is_public_and_moves_only_the_decoder() -> None:
    import torch as th

    model = MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", seed=0, **{**TINY_CDCEM, "learning_rate": 1e-2})
    with pytest.raises(ValueError, match="learn"):
        model.train_decoder(th.Generator().manual_seed(0))  # nothing stored yet
    model.learn(30)  # random steps only: no update yet
    decoder = [p.detach().clone() for p in model.policy.decoder.parameters()]
    dynamics = [p.detach().clone() for p in model.policy.dynamics.parameters()]
    model.train_decoder(th.Generator().manual_seed(0))
    assert any(not th.equal(a, b) for a, b in zip(decoder, model.policy.decoder.parameters()))
    assert all(th.equal(a, b) for a, b in zip(dynamics, model.policy.dynamics.parameters()))
    assert all(p.requires_grad for p in model.policy.dynamics.parameters())  # unfrozen again
    cem = MPCCEM("MlpPolicy", "SafeHazardPoint-v0", seed=0, **TINY)
    cem.learn(30)
    with pytest.raises(ValueError, match="no decoder"):
        cem.train_decoder(th.Generator().manual_seed(0))
