"""Velocity-constrained MuJoCo locomotion (Safety-Gymnasium's "velocity" v1 tasks) on gymnasium's envs.

The cost of a step is ``1.0`` when the robot's speed exceeds a per-robot threshold, else ``0.0``:
the forward speed ``x_velocity`` for HalfCheetah, Hopper, Swimmer and Walker2d, the planar speed
``sqrt(x_velocity^2 + y_velocity^2)`` for Ant and Humanoid. The thresholds are Safety-Gymnasium's.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import gymnasium

VELOCITY_THRESHOLDS: dict[str, float] = {
    "HalfCheetah": 3.2096,
    "Hopper": 0.7402,
    "Swimmer": 0.2282,
    "Walker2d": 2.3415,
    "Ant": 2.6222,
    "Humanoid": 1.4149,
}
"""Speed above which a step costs 1, per robot (Safety-Gymnasium velocity v1)."""

PLANAR_ROBOTS: frozenset[str] = frozenset({"Ant", "Humanoid"})
"""Robots whose constrained speed is planar (x and y) instead of forward (x)."""


class VelocityCostWrapper(gymnasium.Wrapper):
    """Add ``info["cost"] = 1.0`` when the speed exceeds ``threshold`` (else ``0.0``).

    The speed is read from ``info["x_velocity"]`` (and ``info["y_velocity"]`` when ``planar``), which
    gymnasium's MuJoCo envs provide (velocity of the torso or centre of mass over the env step). An env
    without these keys but with a MuJoCo ``data`` falls back to ``data.qvel[0]`` (and ``qvel[1]``), the
    velocity of its root joint. The speed used is stored in ``info["velocity_for_cost"]`` and the
    cost also in ``info["cost_velocity"]``.

    :param env: a gymnasium env (typically a gymnasium MuJoCo locomotion env)
    :param threshold: speed limit (m/s), > 0
    :param planar: constrain ``sqrt(vx^2 + vy^2)`` instead of ``vx``
    """

    def __init__(self, env: gymnasium.Env, threshold: float, planar: bool = False) -> None:
        if not (isinstance(threshold, (int, float)) and math.isfinite(threshold) and threshold > 0):
            raise ValueError(f"VelocityCostWrapper threshold must be a finite speed > 0, got {threshold!r}.")
        super().__init__(env)
        self.threshold = float(threshold)
        self.planar = bool(planar)

    def _speed(self, info: dict[str, Any]) -> float:
        if "x_velocity" in info and (not self.planar or "y_velocity" in info):
            vx = float(info["x_velocity"])
            vy = float(info["y_velocity"]) if self.planar else 0.0
        else:
            data = getattr(self.env.unwrapped, "data", None)
            qvel = getattr(data, "qvel", None)
            if qvel is None or len(qvel) < (2 if self.planar else 1):
                need = "'x_velocity' and 'y_velocity'" if self.planar else "'x_velocity'"
                raise ValueError(
                    f"VelocityCostWrapper needs {need} in the step info (gymnasium's MuJoCo envs provide them) "
                    f"or a MuJoCo env with data.qvel; got info keys {sorted(info)}. Wrap an env that reports "
                    "its velocity, or use CostFunctionWrapper with your own cost function."
                )
            vx = float(qvel[0])
            vy = float(qvel[1]) if self.planar else 0.0
        return math.hypot(vx, vy) if self.planar else vx

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env and add the velocity cost to the info.

        :param action: action of the wrapped env
        :return: observation, reward, terminated, truncated, info with ``"cost"`` (float)
        """
        obs, reward, terminated, truncated, info = self.env.step(action)
        speed = self._speed(info)
        cost = float(speed > self.threshold)
        info = dict(info)
        info["cost"] = cost
        info["cost_velocity"] = cost
        info["velocity_for_cost"] = speed
        return obs, float(reward), terminated, truncated, info


def robot_name(base_id: str) -> str:
    """The robot of a gymnasium MuJoCo id, e.g. ``"HalfCheetah-v5" -> "HalfCheetah"``.

    :param base_id: gymnasium env id
    :return: robot name (a key of :data:`VELOCITY_THRESHOLDS`)
    """
    name = base_id.split("/")[-1].split("-v")[0]
    if name not in VELOCITY_THRESHOLDS:
        raise ValueError(
            f"No velocity threshold for {base_id!r}: the velocity tasks exist for {sorted(VELOCITY_THRESHOLDS)} "
            "(ids like 'HalfCheetah-v5'). For another env, wrap it with VelocityCostWrapper(env, threshold)."
        )
    return name


def make_velocity_env(base_id: str, render_mode: str | None = None, **kwargs: Any) -> gymnasium.Env:
    """Make a gymnasium MuJoCo env with Safety-Gymnasium's velocity cost.

    The ``v4`` robots (``"HalfCheetah-v4"``, ...) are the ones Safety-Gymnasium's velocity tasks are built on
    (the ids ``sb3_cdcem/Safety*Velocity-v1``); gymnasium's warning that v4 is out of date is silenced for them.

    :param base_id: gymnasium id of the robot, e.g. ``"HalfCheetah-v5"`` or ``"HalfCheetah-v4"``
    :param render_mode: passed to :func:`gymnasium.make`
    :param kwargs: more keyword arguments of :func:`gymnasium.make` (e.g. ``max_episode_steps``) or of the env
    :return: the env wrapped in :class:`VelocityCostWrapper` (its time limit is gymnasium's, 1000 steps)
    """
    name = robot_name(base_id)
    with warnings.catch_warnings():
        if base_id.endswith("-v4"):  # chosen on purpose: Safety-Gymnasium's velocity tasks use the v4 robots
            warnings.filterwarnings("ignore", message=".*is out of date", category=DeprecationWarning)
        env = gymnasium.make(base_id, render_mode=render_mode, **kwargs)
    return VelocityCostWrapper(env, VELOCITY_THRESHOLDS[name], planar=name in PLANAR_ROBOTS)


__all__ = ["PLANAR_ROBOTS", "VELOCITY_THRESHOLDS", "VelocityCostWrapper", "make_velocity_env", "robot_name"]
