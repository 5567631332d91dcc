"""Episodic-cost bookkeeping: the cost column of monitor files."""

from __future__ import annotations

from typing import Any

import gymnasium as gym


class EpisodeCostInfo(gym.Wrapper):
    """Sums ``info["cost"]`` over an episode and puts the sum in ``info["episode_cost"]`` at its last step.

    Wrapped inside SB3's ``Monitor`` with ``info_keywords=("episode_cost",)`` it gives monitor CSVs an
    episodic-cost column. A step without ``info["cost"]`` counts as cost 0.

    :param env: the environment
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._episode_cost = 0.0

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._episode_cost = 0.0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._episode_cost += float(info.get("cost", 0.0))
        if terminated or truncated:
            info = dict(info)
            info["episode_cost"] = self._episode_cost
        return obs, reward, terminated, truncated, info
