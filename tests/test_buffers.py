"""Tests of CostReplayBuffer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_cdcem.common.mpc.buffers import CostReplayBuffer, CostReplayBufferSamples
from sb3_cdcem.envs.hazard_point import HazardPointEnv

OBS_SPACE = spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32)
ACT_SPACE = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


def _fill(buffer: CostReplayBuffer, n_steps: int, episode_lengths: list[int], seed: int = 0) -> None:
    """Fill with synthetic streams: obs = [global step t, env index, step within episode]."""
    rng = np.random.default_rng(seed)
    n_envs = buffer.n_envs
    ep_step = np.zeros(n_envs, dtype=int)
    ep_len = np.array([episode_lengths[e % len(episode_lengths)] for e in range(n_envs)])
    for t in range(n_steps):
        obs = np.stack([[t, e, ep_step[e]] for e in range(n_envs)]).astype(np.float32)
        next_obs = obs.copy()
        next_obs[:, 0] += 1
        next_obs[:, 2] += 1
        done = ep_step + 1 >= ep_len
        truncated = done & (np.arange(n_envs) % 2 == 0)  # even envs time out, odd envs terminate
        infos = [{"cost": float(t * 10 + e), "TimeLimit.truncated": bool(truncated[e])} for e in range(n_envs)]
        action = rng.uniform(-1, 1, size=(n_envs, 2)).astype(np.float32)
        buffer.add(obs, next_obs, action, obs[:, 0] * 0.5, done, infos)
        ep_step = np.where(done, 0, ep_step + 1)


def test_add_and_sample_costs() -> None:
    buffer = CostReplayBuffer(100, OBS_SPACE, ACT_SPACE, device="cpu", n_envs=2)
    _fill(buffer, 30, [7, 5])
    samples = buffer.sample(64)
    assert isinstance(samples, CostReplayBufferSamples)
    assert samples.observations.shape == (64, 3) and samples.costs.shape == (64, 1)
    assert samples.rewards.shape == (64, 1) and samples.dones.shape == (64, 1)
    t, e = samples.observations[:, 0], samples.observations[:, 1]
    th.testing.assert_close(samples.costs[:, 0], t * 10 + e)
    th.testing.assert_close(samples.rewards[:, 0], t * 0.5)
    th.testing.assert_close(samples.next_observations[:, 0], t + 1)
    assert set(e.tolist()) == {0.0, 1.0}  # both envs are sampled
    # Timeouts are masked out of dones: env 0 (truncations) never has a done, env 1 (terminations) does.
    assert samples.dones[e == 0].sum() == 0
    assert samples.costs.dtype == th.float32 and samples.costs.device == th.device("cpu")


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        CostReplayBuffer(10, OBS_SPACE, ACT_SPACE, optimize_memory_usage=True, handle_timeout_termination=False)
    buffer = CostReplayBuffer(10, OBS_SPACE, ACT_SPACE, device="cpu")
    with pytest.raises(ValueError, match="cost"):
        buffer.add(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 2)), np.zeros(1), np.zeros(1), [{}])
    assert buffer.pos == 0  # nothing written
    with pytest.raises(ValueError, match="No window"):
        buffer.sample_windows(4, 3)
    with pytest.raises(ValueError, match="length"):
        buffer.sample_windows(4, 0)


def _check_windows(w: CostReplayBufferSamples, length: int) -> None:
    obs, nxt = w.observations, w.next_observations
    assert obs.shape[1:] == (length, 3) and w.costs.shape[1:] == (length, 1) and w.actions.shape[1:] == (length, 2)
    # One env, consecutive global steps, consecutive steps within one episode.
    assert (obs[:, :, 1] == obs[:, :1, 1]).all()
    assert (obs[:, 1:, 0] - obs[:, :-1, 0] == 1).all()
    assert (obs[:, 1:, 2] - obs[:, :-1, 2] == 1).all()
    th.testing.assert_close(nxt[:, :-1], obs[:, 1:])
    th.testing.assert_close(w.costs[..., 0], obs[..., 0] * 10 + obs[..., 1])


@pytest.mark.parametrize("n_steps", [23, 57])  # not full / full and wrapped around
def test_sample_windows(n_steps: int) -> None:
    np.random.seed(0)
    buffer = CostReplayBuffer(40, OBS_SPACE, ACT_SPACE, device="cpu", n_envs=2)
    _fill(buffer, n_steps, [6, 9])
    w = buffer.sample_windows(500, 4)
    _check_windows(w, 4)
    assert w.observations.shape == (500, 4, 3)
    # Windows may end on an episode end (env 1 terminates: its done shows), never contain one before it.
    assert w.dones[:, :-1].sum() == 0 and w.dones[:, -1].sum() > 0
    if n_steps > 20:  # full: the oldest kept step is n_steps - 20 (20 steps per env)
        assert w.observations[..., 0].min() >= n_steps - 20
    # Windows as long as an episode fit only exactly on it: env 0 has length 6 episodes.
    w6 = buffer.sample_windows(50, 6)
    _check_windows(w6, 6)
    starts = buffer.valid_window_starts(6)
    assert len(starts) > 0
    with pytest.raises(ValueError, match="No window"):
        buffer.sample_windows(3, 10)  # longer than every episode


def test_windows_do_not_cross_write_pointer() -> None:
    # One endless episode: the only discontinuity is the write pointer of the full buffer.
    buffer = CostReplayBuffer(10, OBS_SPACE, ACT_SPACE, device="cpu", n_envs=1)
    _fill(buffer, 25, [1000])
    starts = buffer.valid_window_starts(3)
    assert len(starts) == 10 - 3 + 1
    w = buffer.sample_windows(200, 3)
    _check_windows(w, 3)
    assert set(w.observations[:, 0, 0].tolist()) == set(range(15, 23))


def test_all_transitions() -> None:
    buffer = CostReplayBuffer(40, OBS_SPACE, ACT_SPACE, device="cpu", n_envs=2)
    _fill(buffer, 30, [6, 9])
    data = buffer.all_transitions()
    assert data.observations.shape == (40, 3) and data.costs.shape == (40, 1)
    t = data.observations[:, 0]
    assert t.tolist() == sorted(t.tolist()) and t.min() == 10 and t.max() == 29  # oldest first, all kept
    th.testing.assert_close(data.costs[:, 0], t * 10 + data.observations[:, 1])
    th.testing.assert_close(data.actions, th.as_tensor(buffer.actions.reshape(-1, 2)[np.argsort(
        buffer.observations[:, :, 0].reshape(-1), kind="stable")]))


def test_vecnormalize_sampling() -> None:
    venv = VecNormalize(DummyVecEnv([HazardPointEnv]), norm_obs=True, norm_reward=False)
    venv.obs_rms.mean = np.array([1.0, 2.0, 3.0, 4.0])
    venv.obs_rms.var = np.array([4.0, 4.0, 4.0, 4.0])
    space = HazardPointEnv().observation_space
    buffer = CostReplayBuffer(10, space, ACT_SPACE, device="cpu")
    obs = np.ones((1, 4), dtype=np.float32)
    buffer.add(obs, obs, np.zeros((1, 2)), np.ones(1), np.zeros(1), [{"cost": 1.0}])
    s = buffer.sample(2, env=venv)
    w = buffer.sample_windows(2, 1, env=venv)
    expected = th.tensor([0.0, -0.5, -1.0, -1.5])
    th.testing.assert_close(s.observations[0], expected, atol=1e-4, rtol=0)
    th.testing.assert_close(w.observations[0, 0], expected, atol=1e-4, rtol=0)
    th.testing.assert_close(buffer.all_transitions().observations[0], th.ones(4))  # unnormalised


def test_off_policy_collection_and_save_load(tmp_path: Path) -> None:
    model = SAC("MlpPolicy", HazardPointEnv(), learning_starts=10_000, buffer_size=500,
                replay_buffer_class=CostReplayBuffer, seed=0, device="cpu")
    model.learn(total_timesteps=150)
    buffer = model.replay_buffer
    assert isinstance(buffer, CostReplayBuffer) and buffer.pos == 150
    obs = th.as_tensor(buffer.observations[:150, 0])
    nxt = th.as_tensor(buffer.next_observations[:150, 0])
    env = HazardPointEnv()
    assert np.array_equal(buffer.costs[:150, 0], env.torch_cost(obs, None, nxt).numpy())
    path = tmp_path / "buffer.pkl"
    model.save_replay_buffer(path)
    model2 = SAC("MlpPolicy", HazardPointEnv(), replay_buffer_class=CostReplayBuffer, buffer_size=500, device="cpu")
    model2.load_replay_buffer(path)
    loaded = model2.replay_buffer
    assert isinstance(loaded, CostReplayBuffer)
    assert np.array_equal(loaded.costs, buffer.costs) and loaded.pos == buffer.pos
    w = loaded.sample_windows(8, 5)
    assert w.costs.shape == (8, 5, 1)
