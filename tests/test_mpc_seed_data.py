"""Data the planner did not collect: ``add_transitions`` (logged data), ``collect_seed_data`` (an existing
controller run in the env) and ``fit_models`` (a fit without ``learn``), and how ``learn`` goes on after them."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from mpc_settings import TINY, TINY_CDCEM
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem import MPCCDCEM, MPCCEM
from sb3_cdcem.envs.building.controllers import NSUController

EPISODE = 20


def _env() -> gym.Env:
    return gym.make("SafeHazardPoint-v0", max_episode_steps=EPISODE, hazard_radius=0.9)


def _logged(t: int, seed: int = 0) -> dict[str, np.ndarray]:
    """``t`` transitions of a proportional controller on SafeHazardPoint, episodes of ``EPISODE`` steps."""
    env = _env()
    rng = np.random.default_rng(seed)
    keys = ("obs", "actions", "rewards", "costs", "next_obs", "dones", "truncated")
    out: dict[str, list[Any]] = {k: [] for k in keys}
    obs, _ = env.reset(seed=seed)
    for _ in range(t):
        action = np.clip(-obs[:2] + rng.normal(0, 0.3, 2), -1, 1).astype(np.float32)
        next_obs, reward, terminated, truncated, info = env.step(action)
        for k, v in zip(keys, (obs, action, reward, info["cost"], next_obs, terminated or truncated,
                               truncated and not terminated)):
            out[k].append(v)
        obs = env.reset()[0] if terminated or truncated else next_obs
    return {k: np.asarray(v) for k, v in out.items()}


def _controller(obs: np.ndarray) -> np.ndarray:
    """A plain callable controller on the batch (n_envs x 4 -> n_envs x 2), slightly beyond the bounds."""
    return -1.5 * obs[:, :2]


# ---------------------------------------------------------------------------------------------------------------------
# add_transitions


def test_add_transitions_stores_what_replay_buffer_add_stores() -> None:
    data = _logged(45)
    model = MPCCEM("MlpPolicy", _env(), seed=0, **TINY)
    assert model.add_transitions(**data) == 45
    ref = MPCCEM("MlpPolicy", _env(), seed=0, **TINY).replay_buffer
    for t in range(45):
        info = {"cost": data["costs"][t], "TimeLimit.truncated": bool(data["truncated"][t])}
        ref.add(data["obs"][t][None], data["next_obs"][t][None], data["actions"][t][None],
                np.array([data["rewards"][t]]), np.array([data["dones"][t]]), [info])
    buf = model.replay_buffer
    assert buf.size() == ref.size() == 45 and buf.pos == ref.pos
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts", "costs"):
        np.testing.assert_array_equal(getattr(buf, name), getattr(ref, name), err_msg=name)
    assert buf.timeouts[:45, 0].sum() == 2 and buf.costs[:45, 0].sum() > 0  # two time-limit ends, some violations
    # Logged data is not this model's env steps: no timesteps, no episode statistics.
    assert model.num_timesteps == 0 and model.total_violations == 0 and len(model.ep_cost_buffer) == 0


def test_add_transitions_wraps_the_ring_and_splits_over_env_columns() -> None:
    data = _logged(30)
    small = MPCCEM("MlpPolicy", _env(), seed=0, **{**TINY, "buffer_size": 8})
    small.add_transitions(**data)
    assert small.replay_buffer.full and small.replay_buffer.pos == 30 % 8
    kept = np.roll(small.replay_buffer.observations[:, 0], -small.replay_buffer.pos, axis=0)
    np.testing.assert_array_equal(kept, data["obs"][-8:])  # the last 8, oldest first from the write pointer
    model = MPCCEM("MlpPolicy", DummyVecEnv([_env, _env]), seed=0, **TINY)
    assert model.add_transitions(**data) == 30
    buf = model.replay_buffer
    assert buf.size() == 15  # per env column
    np.testing.assert_array_equal(buf.observations[:15, 0], data["obs"][:15])  # block e in column e, in order
    np.testing.assert_array_equal(buf.observations[:15, 1], data["obs"][15:])
    with pytest.raises(ValueError, match=r"n_envs=2 .* T=29 is not a multiple"):
        model.add_transitions(**{k: v[:29] for k, v in data.items()})


@pytest.mark.parametrize(("change", "message"), [
    (dict(obs=np.zeros((10, 3))), r"obs must have shape T x 4 .* got \(10, 3\)"),
    (dict(actions=np.zeros((10, 3))), r"actions must have shape 10 x 2 \(T = len\(obs\) = 10\), got \(10, 3\)"),
    (dict(next_obs=np.zeros((9, 4))), r"next_obs must have shape 10 x 4"),
    (dict(rewards=np.zeros((10, 2))), r"rewards must have shape 10 "),
    (dict(costs=np.zeros(11)), r"costs must have shape 10 "),
    (dict(dones=np.zeros(9, dtype=bool)), r"dones must have shape \(10,\)"),
    (dict(dones=np.full(10, 0.5)), r"dones must hold booleans"),
    (dict(obs=np.array([["a"] * 4] * 10)), r"obs must be a numeric array"),
])
def test_add_transitions_refuses_bad_shapes_naming_the_argument(change: dict, message: str) -> None:
    model = MPCCEM("MlpPolicy", _env(), seed=0, **TINY)
    with pytest.raises(ValueError, match=message):
        model.add_transitions(**{**_logged(10), **change})
    assert model.replay_buffer.size() == 0


def test_add_transitions_refuses_non_finite_values_and_actions_out_of_bounds_with_the_index() -> None:
    model = MPCCEM("MlpPolicy", _env(), seed=0, **TINY)
    data = _logged(10)
    next_obs = data["next_obs"].copy()
    next_obs[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"next_obs holds a non-finite value \(nan\) at index \(3, 1\)"):
        model.add_transitions(**{**data, "next_obs": next_obs})
    costs = data["costs"].astype(float)
    costs[5] = np.inf
    with pytest.raises(ValueError, match=r"costs holds a non-finite value \(inf\) at index 5"):
        model.add_transitions(**{**data, "costs": costs})
    actions = data["actions"].copy()
    actions[2, 0] = 1.2
    with pytest.raises(ValueError, match=r"actions\[2, 0\] = 1.2\d* is outside the action space \[-1.0, 1.0\]"):
        model.add_transitions(**{**data, "actions": actions})
    truncated = data["truncated"].copy()
    truncated[4] = True
    with pytest.raises(ValueError, match=r"truncated\[4\] is True but dones\[4\] is False"):
        model.add_transitions(**{**data, "truncated": truncated})
    assert model.replay_buffer.size() == 0  # nothing was stored
    # float64 actions on the bound are no violation (compared as stored, float32)
    assert model.add_transitions(**{**data, "actions": np.clip(data["actions"].astype(np.float64) * 10, -1, 1)}) == 10


def test_logged_data_fit_and_plan_with_a_model_loaded_without_env(tmp_path) -> None:
    model = MPCCDCEM("MlpPolicy", _env(), seed=1, use_env_functions=False, **TINY_CDCEM)
    model.save(tmp_path / "untrained.zip")
    loaded = MPCCDCEM.load(tmp_path / "untrained.zip")
    assert loaded.get_env() is None
    loaded.add_transitions(**_logged(60))
    before = [p.detach().clone() for p in loaded.policy.dynamics.parameters()]
    stats = loaded.fit_models(decoder=True)
    assert {"dynamics_loss", "dynamics_val_mse", "cost_model_loss", "cost_model_accuracy", "reward_model_loss",
            "decoder_objective"} <= set(stats)
    assert stats["n_transitions"] == 60 and stats["n_updates"] == 1 == loaded._n_updates
    assert all(np.isfinite(v) for v in stats.values())
    assert any(not np.allclose(b, a.detach()) for b, a in zip(before, loaded.policy.dynamics.parameters()))
    action, _ = loaded.predict(np.array([[-1.0, 0.0, 0.0, 0.0]], dtype=np.float32), deterministic=True)
    assert action.shape == (1, 2) and np.all(np.abs(action) <= 1)


def test_fit_models_refuses_an_empty_buffer_and_a_missing_decoder() -> None:
    model = MPCCEM("MlpPolicy", _env(), seed=0, **TINY)
    with pytest.raises(ValueError, match="replay buffer, which is empty"):
        model.fit_models()
    model.add_transitions(**_logged(40))
    with pytest.raises(ValueError, match=r"decoder=True\): the model has no decoder"):
        model.fit_models(decoder=True)
    with pytest.raises(ValueError, match="decoder must be True or False"):
        model.fit_models(decoder="yes")  # type: ignore[arg-type]
    assert model._n_updates == 0
    assert "decoder_objective" not in model.fit_models()


# ---------------------------------------------------------------------------------------------------------------------
# collect_seed_data


def test_collect_seed_data_runs_the_default_schedule_on_a_building_day() -> None:
    env = gym.make("SafeBuildingComfort-v0", episode_days=1)
    model = MPCCEM("MlpPolicy", env, seed=3, **{**TINY, "learning_starts": 144})
    stats = model.collect_seed_data(NSUController(), 144, reset_options={"start": (5, 2)})
    assert stats["steps"] == 144 and stats["episodes"] == 1
    buf = model.replay_buffer
    assert buf.size() == 144 and model.num_timesteps == 144
    # The same day stepped by hand: the stored transitions are the env's, with its info["cost"].
    ref = gym.make("SafeBuildingComfort-v0", episode_days=1)
    obs, _ = ref.reset(seed=3, options={"start": (5, 2)})
    nsu, costs = NSUController(), []
    for t in range(144):
        action = nsu.predict(obs)[0]
        np.testing.assert_allclose(buf.observations[t, 0], obs, rtol=1e-6)
        np.testing.assert_array_equal(buf.actions[t, 0], action)
        obs, _, _, truncated, info = ref.step(action)
        costs.append(info["cost"])
    np.testing.assert_allclose(buf.next_observations[143, 0], obs, rtol=1e-6)  # the terminal observation
    np.testing.assert_allclose(buf.costs[:144, 0], costs)
    assert truncated and buf.timeouts[143, 0] and buf.dones[143, 0] and not buf.dones[:143, 0].any()
    assert stats["cost"] == pytest.approx(sum(costs)) and sum(costs) > 0  # 2 May: NSU is too warm 5 steps
    assert list(model.ep_cost_buffer) == [pytest.approx(sum(costs))]
    assert model.total_violations == stats["violations"] == sum(c > 0 for c in costs)
    assert len(model.ep_info_buffer) == 1 and model.ep_info_buffer[0]["l"] == 144


def test_collect_seed_data_with_a_callable_continues_into_learn() -> None:
    model = MPCCEM("MlpPolicy", _env(), seed=0, **TINY)
    stats = model.collect_seed_data(_controller, 50)
    buf = model.replay_buffer
    assert stats["steps"] == 50 == buf.size() == model.num_timesteps and stats["episodes"] == 2
    assert np.abs(buf.actions[:50]).max() == pytest.approx(1.0)  # clipped to the bounds, as the env received them
    assert list(model.ep_cost_buffer) == [buf.costs[:20, 0].sum(), buf.costs[20:40, 0].sum()]
    assert buf.timeouts[[19, 39], 0].all() and buf.timeouts[:50, 0].sum() == 2
    np.testing.assert_array_equal(buf.next_observations[:49, 0][buf.dones[:49, 0] == 0],
                                  buf.observations[1:50, 0][buf.dones[:49, 0] == 0])
    model.fit_models()
    model.learn(40, reset_num_timesteps=False)  # continues the episode in progress and the counters
    assert model.num_timesteps == 90 and buf.size() == 90
    assert len(model._plan_times) == 40  # learning_starts (40) was reached by the seed data: every step planned
    assert model._n_updates == 2  # fit_models, then learn's update update_interval (40) steps after it (at 90)
    np.testing.assert_array_equal(buf.observations[50, 0], buf.next_observations[49, 0])
    assert len(model.ep_cost_buffer) == 4


def test_collect_seed_data_in_another_env_leaves_the_models_env_as_it_was() -> None:
    model = MPCCEM("MlpPolicy", _env(), seed=0, **TINY)
    model.learn(5)
    last_obs = model._last_obs.copy()
    other = gym.make("SafeHazardPoint-v0", max_episode_steps=10, hazard_radius=0.9)
    stats = model.collect_seed_data(_controller, 15, env=other)
    assert stats["steps"] == 15 and stats["episodes"] == 1 and model.num_timesteps == 20
    np.testing.assert_array_equal(model._last_obs, last_obs)
    assert model.replay_buffer.timeouts[14, 0] and model.replay_buffer.dones[[4, 14], 0].tolist() == [0, 1]
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        model.collect_seed_data(_controller, 5, env=gym.make("SafeBuildingComfort-v0", episode_days=1))
    with pytest.raises(ValueError, match="env has 2 envs, the replay buffer 1"):
        model.collect_seed_data(_controller, 5, env=DummyVecEnv([_env, _env]))


def test_collect_seed_data_steps_every_env_of_a_vec_env() -> None:
    model = MPCCEM("MlpPolicy", DummyVecEnv([_env, _env]), seed=0, **TINY)
    stats = model.collect_seed_data(_controller, 5)  # rounded up to whole VecEnv steps
    assert stats["steps"] == 6 == model.num_timesteps and model.replay_buffer.size() == 3
    assert not np.array_equal(model.replay_buffer.observations[:3, 0], model.replay_buffer.observations[:3, 1])


def test_collect_seed_data_refuses_bad_controllers_and_settings() -> None:
    model = MPCCEM("MlpPolicy", _env(), seed=0, **TINY)
    with pytest.raises(ValueError, match="controller must have SB3's predict"):
        model.collect_seed_data(42, 10)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n_steps must be an integer >= 1"):
        model.collect_seed_data(_controller, 0)
    with pytest.raises(ValueError, match=r"returned actions of shape \(1, 3\) .* expected 1 x 2"):
        model.collect_seed_data(lambda obs: np.zeros((1, 3)), 10)
    with pytest.raises(ValueError, match="non-finite action"):
        model.collect_seed_data(lambda obs: np.full((1, 2), np.nan), 10)
    assert model.replay_buffer.size() == 0 and model.num_timesteps == 0


# ---------------------------------------------------------------------------------------------------------------------
# learn after seed data: counters, learning_starts, save / load, reproducibility


def test_fit_before_learn_counts_and_learn_takes_no_random_steps() -> None:
    model = MPCCEM("MlpPolicy", _env(), seed=0, **{**TINY, "learning_starts": 40, "update_interval": 20})
    model.add_transitions(**_logged(40))
    model.fit_models()
    assert model._n_updates == 1
    model.learn(25)  # reset_num_timesteps=True: a new run, but the buffer already holds learning_starts
    assert model.num_timesteps == 25 and len(model._plan_times) == 25  # planned from the first step
    assert model._n_updates == 2  # the fit before learn and learn's update at step 20
    model.learn(20)  # the counter is the model's life's, as in SB3 (only the run's counters start again)
    assert model._n_updates == 3


def test_save_replay_buffer_keeps_the_seed_data(tmp_path) -> None:
    model = MPCCEM("MlpPolicy", _env(), seed=0, **TINY)
    model.collect_seed_data(_controller, 30)
    model.add_transitions(**_logged(12))
    model.fit_models()
    model.save(tmp_path / "m.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    loaded = MPCCEM.load(tmp_path / "m.zip", env=_env())
    loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    assert loaded.replay_buffer.size() == 42 and loaded.num_timesteps == 30 and loaded._n_updates == 1
    for name in ("observations", "actions", "costs", "timeouts", "dones"):
        np.testing.assert_array_equal(getattr(loaded.replay_buffer, name), getattr(model.replay_buffer, name))
    loaded.learn(10, reset_num_timesteps=False)
    assert loaded.num_timesteps == 40 and len(loaded._plan_times) == 10


def _seeded_run() -> np.ndarray:
    model = MPCCDCEM("MlpPolicy", _env(), seed=7, **TINY_CDCEM)
    model.collect_seed_data(_controller, 25)
    model.add_transitions(**_logged(20, seed=1))
    model.fit_models(decoder=True)
    model.learn(30)
    return model.replay_buffer.actions[: model.replay_buffer.size(), 0].copy()


def test_a_seeded_run_with_seed_data_is_reproducible() -> None:
    first, second = _seeded_run(), _seeded_run()
    assert first.shape == (75, 2)
    np.testing.assert_array_equal(first, second)
