"""make_cost_vec_env: one path for the cost from the env and its wrappers to the algorithm and the monitor file."""

from __future__ import annotations

import csv
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from sb3_cdcem.common.env_util import make_cost_vec_env
from sb3_cdcem.common.evaluation import evaluate_with_cost
from sb3_cdcem.envs.wrappers import CostFunctionWrapper


def _unit_cost(env: gym.Env) -> gym.Env:
    return CostFunctionWrapper(env, lambda obs, action, next_obs, info: 1.0)  # every step costs 1


class _Zero:
    def predict(self, obs: np.ndarray, state=None, episode_start=None, deterministic: bool = True):  # noqa: ANN001
        return np.zeros((obs.shape[0], 2), dtype=np.float32), state


def _monitor_rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "0.monitor.csv") as handle:
        handle.readline()  # the JSON header
        return list(csv.DictReader(handle))


def test_a_wrapper_cost_reaches_the_monitor_file(tmp_path: Path) -> None:
    env = make_cost_vec_env("SafeHazardPoint-v0", n_envs=1, seed=0, monitor_dir=str(tmp_path),
                            wrapper_class=_unit_cost)
    env.reset()
    seen, steps = 0.0, 0
    while True:
        _, _, dones, infos = env.step(np.zeros((1, 2), dtype=np.float32))
        seen += infos[0]["cost"]
        steps += 1
        if dones[0]:
            break
    env.close()
    rows = _monitor_rows(tmp_path)
    assert float(rows[0]["episode_cost"]) == pytest.approx(seen) == pytest.approx(steps)
    assert int(rows[0]["l"]) == steps


def test_evaluation_counts_the_wrapper_cost(tmp_path: Path) -> None:
    env = make_cost_vec_env("SafeHazardPoint-v0", n_envs=1, seed=0, wrapper_class=_unit_cost)
    _, costs, lengths = evaluate_with_cost(_Zero(), env, n_eval_episodes=2)
    np.testing.assert_allclose(costs, lengths)


def test_missing_cost_is_an_error_in_the_monitor_column() -> None:
    env = make_cost_vec_env("Pendulum-v1", n_envs=1, seed=0)
    env.reset()
    with pytest.raises(ValueError, match=r"no info\['cost'\]"):
        env.step(np.zeros((1, 1), dtype=np.float32))
