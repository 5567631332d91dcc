"""A saved and reloaded MPC model keeps its training counters; set_env and reset_num_timesteps do what they say."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from mpc_settings import TINY, TINY_CDCEM
from stable_baselines3.common.callbacks import BaseCallback

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem import MPCCDCEM, MPCCEM
from sb3_cdcem.common.mpc.base import BaseMPC

N = 70  # half of the run: updates at 40, 80, 120 (TINY: learning_starts 40, update_interval 40)
EPISODE = 30  # episodes end at 30, 60, 90, 120: the one running at step N spans the save


def _env() -> gym.Env:
    # A large hazard next to the start, so that random and planned steps alike violate the constraint often.
    return gym.make("SafeHazardPoint-v0", max_episode_steps=EPISODE, hazard_radius=0.9)


class _Snapshot(BaseCallback):
    """Records the counters of the run as they are after step ``at`` (and the update that may follow it)."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at, self.counters = at, None

    def _on_step(self) -> bool:
        # on_step of step at + 1 comes before that step enters the counters: they are those after step ``at``.
        if self.num_timesteps == self.at + 1:
            violations, window, updates, _ = _counters(self.model)
            self.counters = (violations, window, updates, self.at)
        return True


def _counters(model: BaseMPC) -> tuple[int, list[float], int, int]:
    return model.total_violations, list(model.ep_cost_buffer), model._n_updates, model.num_timesteps


def _from_buffer(model: BaseMPC, start: int = 0) -> tuple[int, list[float]]:
    """Violations and finished episodes' costs recomputed from the stored steps ``start:`` (one env)."""
    n = model.replay_buffer.size()
    costs, dones = model.replay_buffer.costs[:n, 0], model.replay_buffer.dones[:n, 0] > 0
    ends = np.flatnonzero(dones) + 1
    episodes = [float(c.sum()) for c in np.split(costs, ends)[: len(ends)]]
    return int(np.count_nonzero(costs[start:] > 0)), episodes


@pytest.mark.parametrize("algo, kwargs", [(MPCCDCEM, TINY_CDCEM), (MPCCEM, TINY)], ids=["mpc_cdcem", "mpc_cem"])
def test_resumed_run_keeps_counting(algo, kwargs, tmp_path) -> None:
    # Run A: 2N steps at once.
    snapshot = _Snapshot(N)
    run_a = algo("MlpPolicy", _env(), seed=0, **kwargs)
    run_a.learn(2 * N, callback=snapshot)
    assert (run_a.total_violations, list(run_a.ep_cost_buffer)) == _from_buffer(run_a)

    # Run B: N steps, save (model and replay buffer), load with the env, N more steps.
    run_b = algo("MlpPolicy", _env(), seed=0, **kwargs)
    run_b.learn(N)
    at_save = _counters(run_b)
    # The first N steps are the same steps in both runs (same seed, same process): the counters agree exactly.
    assert at_save == snapshot.counters
    assert at_save[0] > 0 and len(at_save[1]) == N // EPISODE and at_save[2] == 1
    run_b.save(tmp_path / "model.zip")
    run_b.save_replay_buffer(tmp_path / "buffer.pkl")
    env = run_b.get_env()
    # force_reset=False: the same env goes on with its episode, so the episode across the save ends as it
    # would have without the save (SB3's default force_reset=True would cut it short and start a new one).
    resumed = algo.load(tmp_path / "model.zip", env=env, force_reset=False)
    resumed.load_replay_buffer(tmp_path / "buffer.pkl")
    assert _counters(resumed) == at_save
    np.testing.assert_array_equal(resumed.cost_tracker.running, run_b.cost_tracker.running)
    resumed.learn(N, reset_num_timesteps=False)

    # What must hold exactly: the schedule (steps, updates) equals the uninterrupted run's ...
    assert resumed.num_timesteps == run_a.num_timesteps == 2 * N
    assert resumed._n_updates == run_a._n_updates == 3
    # ... and the counters are those of all 2N steps, not of the last N. The steps after the load are not the
    # uninterrupted run's (load re-seeds the RNGs with `seed` in _setup_model and the planner's noise generator
    # starts again), so the values are checked against the resumed run's own 2N stored steps.
    violations, episodes = _from_buffer(resumed)
    assert resumed.replay_buffer.size() == 2 * N
    assert resumed.total_violations == violations == at_save[0] + _from_buffer(resumed, start=N)[0]
    assert resumed.total_violations > _from_buffer(resumed, start=N)[0]  # a reset counter would count only these
    assert list(resumed.ep_cost_buffer) == episodes
    assert len(episodes) == (2 * N) // EPISODE and episodes[: len(at_save[1])] == at_save[1]
    assert resumed._episode_num == run_a._episode_num == len(episodes)


def test_set_env_drops_only_the_unfinished_episode() -> None:
    model = MPCCEM("MlpPolicy", _env(), seed=0, **TINY)
    model.learn(25)  # random steps (learning_starts 40): the first episode is 25 steps in, inside the hazard
    violations = model.total_violations
    assert violations > 0 and len(model.ep_cost_buffer) == 0 and model._n_updates == 0
    assert model.cost_tracker.running[0] == violations  # the unfinished episode's cost so far (0/1 costs)
    model.set_env(_env())
    assert model.cost_tracker.running.tolist() == [0.0]
    assert (model.total_violations, len(model.ep_cost_buffer)) == (violations, 0)
    # The new env starts a new episode, which ends EPISODE steps later; the update schedule goes on (an update
    # at step 40, 15 steps after set_env).
    model.learn(EPISODE, reset_num_timesteps=False)
    assert model.num_timesteps == 25 + EPISODE and model._n_updates == 1
    new_costs = model.replay_buffer.costs[25 : 25 + EPISODE, 0]
    assert list(model.ep_cost_buffer) == [float(new_costs.sum())]
    assert model.total_violations == violations + int(np.count_nonzero(new_costs > 0))


def test_reset_num_timesteps_starts_the_counters_again() -> None:
    model = MPCCEM("MlpPolicy", _env(), seed=0, **TINY)
    model.learn(2 * EPISODE)
    assert model.total_violations > 0 and model._n_updates == 1
    first = model.replay_buffer.size()
    model.learn(EPISODE)  # reset_num_timesteps=True: a new run (the replay buffer is kept)
    costs = model.replay_buffer.costs[first : first + EPISODE, 0]
    # 30 steps: no update yet in the new run; _n_updates counts the model's life's updates, as in SB3
    assert model.num_timesteps == EPISODE and model._n_updates == 1
    assert model.total_violations == int(np.count_nonzero(costs > 0))
    assert list(model.ep_cost_buffer) == [float(costs.sum())]
