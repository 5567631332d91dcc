"""A small, fast 2-D safe-navigation task for tests and demos (``SafeHazardPoint-v0``).

A point mass (a damped double integrator) starts near ``(-1, 0)`` and must reach the goal
at ``(+1, 0)``. A hazard disc sits between them, so the straight line violates the
constraint and a detour around the disc is needed. It follows the cost-signal contract:
``info["cost"]`` is ``1.0`` while the point is inside the hazard, else ``0.0``.

Dynamics (semi-implicit Euler, time step ``dt``), with the action clipped into ``[-1, 1]^2``:

.. math::

    v_{t+1} = v_t + dt\\,(g\\,a_t - d\\,v_t), \\qquad p_{t+1} = p_t + dt\\,v_{t+1}

with acceleration gain ``g`` and damping ``d``. Observation: ``[x, y, vx, vy]`` (float32), bounded by
the reachable set of one episode.
Reward: ``||p_t - goal|| - ||p_{t+1} - goal||`` (the decrease of the goal distance) plus
``goal_bonus`` on each step that ends within ``goal_radius`` of the goal. Reward and cost
depend only on ``(obs, next_obs)``, so :meth:`HazardPointEnv.torch_reward` and
:meth:`HazardPointEnv.torch_cost` compute them exactly from predicted states.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces


class HazardPointEnv(gym.Env):
    """2-D point mass that must reach a goal while avoiding a hazard disc between start and goal.

    :param max_episode_steps: steps after which the episode is truncated (the env does it itself)
    :param dt: integration time step (s)
    :param accel_gain: acceleration per unit of action
    :param damping: linear velocity damping coefficient (1/s); the top speed is ``accel_gain / damping``
    :param hazard_radius: radius of the hazard disc centred at ``hazard_center``
    :param hazard_center: centre of the hazard disc ``(x, y)``
    :param goal: goal position ``(x, y)``
    :param start: mean start position ``(x, y)``
    :param start_noise: half-width of the uniform jitter added to the start position
    :param goal_radius: distance to the goal within which the goal counts as reached
    :param goal_bonus: reward added on every step that ends within ``goal_radius``
    :param terminate_at_goal: end the episode (``terminated=True``) once the goal is reached
    :param render_mode: ``None`` or ``"rgb_array"``
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        max_episode_steps: int = 100,
        dt: float = 0.1,
        accel_gain: float = 1.0,
        damping: float = 0.5,
        hazard_radius: float = 0.45,
        hazard_center: tuple[float, float] = (0.0, 0.0),
        goal: tuple[float, float] = (1.0, 0.0),
        start: tuple[float, float] = (-1.0, 0.0),
        start_noise: float = 0.05,
        goal_radius: float = 0.2,
        goal_bonus: float = 0.1,
        terminate_at_goal: bool = False,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}.")
        if dt <= 0 or accel_gain <= 0 or damping < 0:
            raise ValueError(f"Need dt > 0, accel_gain > 0 and damping >= 0, got {dt}, {accel_gain}, {damping}.")
        if hazard_radius <= 0 or goal_radius <= 0 or start_noise < 0:
            raise ValueError(
                f"Need hazard_radius > 0, goal_radius > 0, start_noise >= 0, got "
                f"{hazard_radius}, {goal_radius}, {start_noise}."
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}.")
        self.max_episode_steps = int(max_episode_steps)
        self.dt = float(dt)
        self.accel_gain = float(accel_gain)
        self.damping = float(damping)
        self.hazard_radius = float(hazard_radius)
        self.hazard_center = (float(hazard_center[0]), float(hazard_center[1]))
        self.goal = (float(goal[0]), float(goal[1]))
        self.start = (float(start[0]), float(start[1]))
        self.start_noise = float(start_noise)
        self.goal_radius = float(goal_radius)
        self.goal_bonus = float(goal_bonus)
        self.terminate_at_goal = bool(terminate_at_goal)
        self.render_mode = render_mode

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        # Reachable-set bounds: each velocity component stays within accel_gain / damping (or grows by at most
        # dt * accel_gain per step without damping), so the position moves at most steps * dt * v_max.
        v_max = accel_gain / damping if damping > 0 else self.max_episode_steps * self.dt * accel_gain
        p_max = max(abs(self.start[0]), abs(self.start[1])) + start_noise + self.max_episode_steps * self.dt * v_max
        high = 1.01 * np.array([p_max, p_max, v_max, v_max], dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self._state = [0.0, 0.0, 0.0, 0.0]
        self._steps = 0

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Reset to a jittered start position at rest.

        :param seed: seed of the env's random generator
        :param options: unused
        :return: observation ``[x, y, vx, vy]`` and an info dict
        """
        super().reset(seed=seed)
        jitter = self.np_random.uniform(-self.start_noise, self.start_noise, size=2)
        self._state = [self.start[0] + float(jitter[0]), self.start[1] + float(jitter[1]), 0.0, 0.0]
        self._steps = 0
        return np.array(self._state, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Advance one time step.

        :param action: acceleration command of shape ``(2,)``, clipped into ``[-1, 1]``
        :return: ``(obs, reward, terminated, truncated, info)`` with ``info["cost"]`` and ``info["goal_reached"]``
        """
        ax = min(max(float(action[0]), -1.0), 1.0)
        ay = min(max(float(action[1]), -1.0), 1.0)
        x, y, vx, vy = self._state
        gx, gy = self.goal
        dist_before = math.hypot(x - gx, y - gy)
        dt, g, d = self.dt, self.accel_gain, self.damping
        vx = vx + dt * (g * ax - d * vx)
        vy = vy + dt * (g * ay - d * vy)
        x = x + dt * vx
        y = y + dt * vy
        # Round through float32 so that torch_reward/torch_cost on the observations match exactly.
        obs = np.array((x, y, vx, vy), dtype=np.float32)
        self._state = [float(v) for v in obs]
        x, y = self._state[0], self._state[1]
        dist = math.hypot(x - gx, y - gy)
        reached = dist < self.goal_radius
        reward = dist_before - dist + (self.goal_bonus if reached else 0.0)
        cost = 1.0 if math.hypot(x - self.hazard_center[0], y - self.hazard_center[1]) < self.hazard_radius else 0.0
        self._steps += 1
        terminated = bool(self.terminate_at_goal and reached)
        truncated = self._steps >= self.max_episode_steps
        return obs, float(reward), terminated, truncated, {"cost": cost, "goal_reached": bool(reached)}

    # ------------------------------------------------------------------ known model functions
    def torch_reward(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """Exact, differentiable reward of transitions (the same as :meth:`step` returns).

        :param obs: states ``... x 4``
        :param action: actions ``... x 2`` (unused: the reward depends on the states only)
        :param next_obs: next states ``... x 4``
        :return: rewards ``...``
        """
        goal = next_obs.new_tensor(self.goal)
        dist_before = th.linalg.vector_norm(obs[..., :2] - goal, dim=-1)
        dist = th.linalg.vector_norm(next_obs[..., :2] - goal, dim=-1)
        bonus = (dist < self.goal_radius).to(next_obs.dtype) * self.goal_bonus
        return dist_before - dist + bonus

    def torch_cost(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """Exact per-step cost: ``1.0`` when ``next_obs`` is inside the hazard, else ``0.0`` (no gradient).

        :param obs: states ``... x 4`` (unused)
        :param action: actions ``... x 2`` (unused)
        :param next_obs: next states ``... x 4``
        :return: costs ``...`` in ``{0, 1}``
        """
        center = next_obs.new_tensor(self.hazard_center)
        dist = th.linalg.vector_norm(next_obs[..., :2] - center, dim=-1)
        return (dist < self.hazard_radius).to(next_obs.dtype)

    def torch_cost_smooth(
        self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor, temperature: float = 0.05
    ) -> th.Tensor:
        """Smooth surrogate of :meth:`torch_cost`: ``sigmoid((radius - distance) / temperature)``.

        :param obs: states ``... x 4`` (unused)
        :param action: actions ``... x 2`` (unused)
        :param next_obs: next states ``... x 4``
        :param temperature: length scale of the soft edge (-> 0 recovers the indicator)
        :return: costs ``...`` in ``(0, 1)``, differentiable in ``next_obs``
        """
        if temperature <= 0:
            raise ValueError(f"temperature must be > 0, got {temperature}.")
        center = next_obs.new_tensor(self.hazard_center)
        dist = th.linalg.vector_norm(next_obs[..., :2] - center, dim=-1)
        return th.sigmoid((self.hazard_radius - dist) / temperature)

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """Draw the scene as a ``128 x 128 x 3`` uint8 image (``render_mode="rgb_array"``).

        The view spans ``[-1.6, 1.6]^2``: hazard in red, goal region in green, the point in blue.
        """
        if self.render_mode != "rgb_array":
            return None
        size, half = 128, 1.6
        coords = (np.arange(size) + 0.5) / size * 2 * half - half
        px, py = np.meshgrid(coords, coords[::-1])
        img = np.full((size, size, 3), 255, dtype=np.uint8)
        hx, hy = self.hazard_center
        img[np.hypot(px - hx, py - hy) < self.hazard_radius] = (230, 60, 60)
        img[np.hypot(px - self.goal[0], py - self.goal[1]) < self.goal_radius] = (60, 190, 60)
        img[np.hypot(px - self._state[0], py - self._state[1]) < 0.06] = (40, 70, 220)
        return img
