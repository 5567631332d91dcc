"""Episodic-cost bookkeeping: one tracker for training, evaluation and the callbacks, and the monitor-file column.

:class:`EpisodeCostTracker` is the one place where per-step costs become episodic costs. It is used by the
MPC algorithms and the on-policy algorithms while they train, by :func:`sb3_cdcem.common.evaluation.evaluate_with_cost`
and :class:`sb3_cdcem.common.callbacks.CostEvalCallback` while they evaluate, and by :class:`EpisodeCostInfo` for
the ``episode_cost`` column of SB3's monitor files. Every one reads the cost with
:func:`sb3_cdcem.common.cost_signal.cost_from_info`, so a step without ``info["cost"]`` is an error everywhere.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_cdcem.common.cost_signal import cost_from_info, costs_from_infos


class EpisodeCostTracker:
    """Per-env running cost sums, the costs of the last finished episodes, and the number of violating steps.

    :param n_envs: number of parallel envs
    :param window: how many finished episodes' costs are kept (SB3's ``stats_window_size``)
    """

    def __init__(self, n_envs: int, window: int = 100) -> None:
        if not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be an int >= 1, got {n_envs!r}.")
        if not isinstance(window, (int, np.integer)) or window < 1:
            raise ValueError(f"window (stats_window_size) must be an int >= 1, got {window!r}.")
        self.running = np.zeros(int(n_envs), dtype=np.float64)
        self.episode_costs: deque[float] = deque(maxlen=int(window))
        self.total_violations = 0
        self.total_episodes = 0

    @property
    def n_envs(self) -> int:
        """Number of envs tracked."""
        return int(self.running.shape[0])

    def reset(self, n_envs: int | None = None) -> None:
        """Forget the unfinished episodes (after an env reset); the finished ones and the counters stay.

        :param n_envs: a new number of envs (None: unchanged)
        """
        self.running = np.zeros(self.n_envs if n_envs is None else int(n_envs), dtype=np.float64)

    def update(self, costs: np.ndarray | Sequence[float], dones: np.ndarray | Sequence[bool]) -> list[float]:
        """Add one vectorised step.

        :param costs: per-env costs of the step, shape ``(n_envs,)``
        :param dones: per-env episode ends of the step (terminated or truncated), shape ``(n_envs,)``
        :return: the costs of the episodes that ended at this step, in env order
        """
        c = np.asarray(costs, dtype=np.float64).reshape(-1)
        d = np.asarray(dones, dtype=bool).reshape(-1)
        if c.shape != self.running.shape or d.shape != self.running.shape:
            raise ValueError(
                f"EpisodeCostTracker tracks {self.n_envs} envs, got costs of shape {c.shape} and dones of "
                f"shape {d.shape}."
            )
        self.running += c
        self.total_violations += int(np.count_nonzero(c > 0))
        finished = self.running[d].tolist()
        self.running[d] = 0.0
        self.episode_costs.extend(finished)
        self.total_episodes += len(finished)
        return finished

    def update_infos(self, infos: Sequence[dict[str, Any]], dones: np.ndarray | Sequence[bool]) -> np.ndarray:
        """Add one VecEnv step from its ``infos``.

        :param infos: the ``infos`` of ``VecEnv.step``
        :param dones: its ``dones``
        :return: the per-env costs of the step (float32, ``(n_envs,)``)
        """
        costs = costs_from_infos(infos)
        self.update(costs, dones)
        return costs

    def update_one(self, env_index: int, cost: float, done: bool) -> float | None:
        """Add the step of one env (for per-env callbacks such as ``evaluate_policy``'s).

        :param env_index: the env
        :param cost: its cost at this step
        :param done: whether its episode ended at this step
        :return: the episode's cost when it ended, else None
        """
        self.running[env_index] += float(cost)
        if cost > 0:
            self.total_violations += 1
        if not done:
            return None
        finished = float(self.running[env_index])
        self.running[env_index] = 0.0
        self.episode_costs.append(finished)
        self.total_episodes += 1
        return finished

    def mean(self) -> float:
        """Mean cost of the kept finished episodes (NaN when none finished)."""
        return float(np.mean(self.episode_costs)) if self.episode_costs else float("nan")


class EpisodeCostInfo(gym.Wrapper):
    """Sums ``info["cost"]`` over an episode and puts the sum in ``info["episode_cost"]`` at its last step.

    Wrapped inside SB3's ``Monitor`` with ``info_keywords=("episode_cost",)`` it gives monitor CSVs an
    episodic-cost column. A step without a valid ``info["cost"]`` raises the same ``ValueError`` as training.

    :param env: the environment
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._tracker = EpisodeCostTracker(1)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._tracker.reset()
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        finished = self._tracker.update_one(0, cost_from_info(info), bool(terminated or truncated))
        if finished is not None:
            info = dict(info)
            info["episode_cost"] = finished
        return obs, reward, terminated, truncated, info
