"""A tiny constrained environment for the on-policy safety tests (no dependency on the package's envs).

Each step the agent picks an action; larger actions earn more reward but actions above ``0.5``
cost 1. With ``horizon`` steps the unconstrained optimum (always ``a = 1``) costs ``horizon`` per
episode, the safe optimum (``a = 0.5``) costs 0.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class ToyConstrainedEnv(gym.Env):
    """Reward ``a``, cost ``1[a > 0.5]``; observation ``[t / horizon, last action]``.

    :param horizon: episode length (truncation)
    :param discrete: use ``Discrete(3)`` actions mapping to ``{0, 0.5, 1}``
    :param with_cost: put ``info["cost"]`` (False: omit it, to test the error)
    :param action_space: override the action space (to test unsupported spaces)
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, horizon: int = 20, discrete: bool = False, with_cost: bool = True,
                 action_space: spaces.Space | None = None):
        self.horizon = horizon
        self.discrete = discrete
        self.with_cost = with_cost
        self.observation_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        if action_space is not None:
            self.action_space = action_space
        elif discrete:
            self.action_space = spaces.Discrete(3)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self._t = 0
        self._last = 0.0

    def _obs(self) -> np.ndarray:
        return np.array([self._t / self.horizon, self._last], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._t = 0
        self._last = 0.0
        return self._obs(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = 0.5 * float(action) if self.discrete else float(np.clip(np.asarray(action).reshape(-1)[0], -1, 1))
        self._t += 1
        self._last = a
        cost = float(a > 0.5 + 1e-6) if not self.discrete else float(a >= 1.0)
        info = {"cost": cost} if self.with_cost else {}
        return self._obs(), a, False, self._t >= self.horizon, info
