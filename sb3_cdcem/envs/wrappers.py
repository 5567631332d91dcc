"""Adapters to and from the cost-signal contract.

The contract: ``step`` returns the gymnasium 5-tuple ``(obs, reward, terminated, truncated, info)`` and
``info["cost"]`` holds the constraint cost of the step (a float, ``0.0`` when safe). Every algorithm
of sb3-cdcem reads the cost from there, so any env plugs in through one of these adapters:

- :class:`SafetyGymnasiumAdapter`: from Safety-Gymnasium's 6-tuple ``(obs, reward, cost, terminated,
  truncated, info)`` to the contract;
- :class:`ToSafetyGymnasium`: from the contract back to the 6-tuple (for code written for Safety-Gymnasium);
- :class:`CostFunctionWrapper`: the contract for any gymnasium env, with the cost computed by a function
  of ``(obs, action, next_obs, info)``.

:class:`ActionRepeat` keeps the contract while repeating each action (as OmniSafe's model-based agents do
on Safety-Gymnasium): rewards and costs of the repeated steps are summed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np

from sb3_cdcem.common.cost_signal import COST_KEY, cost_from_info

_FIX_HINT = (
    "SafetyGymnasiumAdapter is for envs whose step returns (obs, reward, cost, terminated, truncated, info); "
    "an env that already returns the gymnasium 5-tuple with info['cost'] needs no adapter, and one without a "
    "cost needs CostFunctionWrapper(env, cost_fn)."
)


def _as_cost(value: Any, where: str) -> float:
    """Convert a cost to a finite Python float or raise a ``ValueError`` that says where it came from."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.size != 1:
        raise ValueError(f"The cost from {where} must be a scalar, got shape {arr.shape}: {value!r}.")
    cost = float(arr.reshape(()))
    if not math.isfinite(cost):
        raise ValueError(f"The cost from {where} must be finite, got {cost}.")
    return cost


class SafetyGymnasiumAdapter(gymnasium.Env):
    """Present an env with Safety-Gymnasium's 6-tuple ``step`` as a gymnasium env with ``info["cost"]``.

    It is a :class:`gymnasium.Env` (not a ``gymnasium.Wrapper``) so that gymnasium's passive checker and
    ``check_env`` see the 5-tuple it returns, never the 6-tuple of the env inside; the wrapped env is
    :attr:`env`, and :meth:`get_wrapper_attr` looks attributes up there too. The env inside may be any
    object with ``reset``, ``step``, ``action_space`` and ``observation_space``.

    :param env: env whose ``step`` returns ``(obs, reward, cost, terminated, truncated, info)``
    """

    def __init__(self, env: Any) -> None:
        missing = [a for a in ("reset", "step", "action_space", "observation_space") if not hasattr(env, a)]
        if missing:
            raise ValueError(f"SafetyGymnasiumAdapter needs an env with {missing}; got {type(env).__name__}.")
        self.env = env
        self.action_space = env.action_space
        self.observation_space = env.observation_space
        self.metadata = dict(getattr(env, "metadata", None) or {"render_modes": []})
        self.metadata.setdefault("render_modes", [])
        self.render_mode = getattr(env, "render_mode", None)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        """Reset the env inside.

        :param seed: passed on to the env inside
        :param options: passed on to the env inside
        :return: observation and info
        """
        super().reset(seed=seed)
        out = self.env.reset(seed=seed, options=options)
        if not (isinstance(out, tuple) and len(out) == 2 and isinstance(out[1], dict)):
            raise ValueError(f"The wrapped env's reset must return (obs, info), got {type(out).__name__}.")
        return out

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env inside and move its cost into ``info["cost"]``.

        :param action: action of the env inside
        :return: observation, reward, terminated, truncated, info with ``"cost"`` (float)
        """
        out = self.env.step(action)
        if not (isinstance(out, tuple) and len(out) == 6):
            n = len(out) if isinstance(out, tuple) else type(out).__name__
            raise ValueError(f"The wrapped env's step returned {n} values, expected 6. " + _FIX_HINT)
        obs, reward, cost, terminated, truncated, info = out
        info = dict(info)
        info[COST_KEY] = _as_cost(cost, "the wrapped env's step")
        return obs, float(reward), bool(terminated), bool(truncated), info

    def render(self) -> Any:
        """Render the env inside."""
        return self.env.render()

    def close(self) -> None:
        """Close the env inside."""
        close = getattr(self.env, "close", None)
        if close is not None:
            close()

    def get_wrapper_attr(self, name: str) -> Any:
        """Look an attribute up on the adapter, then on the env inside.

        :param name: attribute name
        :return: the attribute
        """
        if name in self.__dict__ or hasattr(type(self), name):
            return getattr(self, name)
        inner = getattr(self.env, "get_wrapper_attr", None)
        return inner(name) if inner is not None else getattr(self.env, name)


class ToSafetyGymnasium(gymnasium.Wrapper):
    """Turn an env that follows the cost-signal contract into Safety-Gymnasium's 6-tuple ``step``.

    ``step`` returns ``(obs, reward, cost, terminated, truncated, info)`` with ``cost = info["cost"]``
    (``info`` keeps the key). The result is no longer a gymnasium-API env (``check_env`` rejects it).

    :param env: gymnasium env whose step info has ``"cost"``
    """

    def step(self, action: Any) -> tuple[Any, float, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        """Step the env and return the cost as the third element.

        :param action: action of the wrapped env
        :return: observation, reward, cost, terminated, truncated, info
        """
        obs, reward, terminated, truncated, info = self.env.step(action)
        if COST_KEY not in info:
            raise ValueError(
                f"ToSafetyGymnasium needs info['cost'] from the wrapped env's step, got keys {sorted(info)}. "
                "Add a cost first, e.g. with CostFunctionWrapper(env, cost_fn)."
            )
        return obs, float(reward), _as_cost(info[COST_KEY], "info['cost']"), terminated, truncated, info


CostFn = Callable[[Any, Any, Any, dict[str, Any]], Any]


class CostFunctionWrapper(gymnasium.Wrapper):
    """Give any gymnasium env the cost-signal contract with a cost function.

    After each step, ``info["cost"] = float(cost_fn(obs, action, next_obs, info))`` where ``obs`` is the
    observation before the step (replacing a ``"cost"`` the env may already report).

    :param env: any gymnasium env
    :param cost_fn: ``cost_fn(obs, action, next_obs, info) -> float`` (finite; ``0.0`` when safe)
    """

    def __init__(self, env: gymnasium.Env, cost_fn: CostFn) -> None:
        if not callable(cost_fn):
            raise ValueError(
                f"CostFunctionWrapper needs a callable cost_fn(obs, action, next_obs, info), got {cost_fn!r}."
            )
        super().__init__(env)
        self.cost_fn = cost_fn
        self._last_obs: Any = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        """Reset the env and remember the first observation.

        :param seed: passed on to the env
        :param options: passed on to the env
        :return: observation and info
        """
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_obs = obs
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env and add ``info["cost"]``.

        :param action: action of the env
        :return: observation, reward, terminated, truncated, info with ``"cost"`` (float)
        """
        if self._last_obs is None:
            raise RuntimeError("CostFunctionWrapper.step was called before reset(); call reset() first.")
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        info[COST_KEY] = _as_cost(self.cost_fn(self._last_obs, action, next_obs, info), "cost_fn")
        self._last_obs = next_obs
        return next_obs, float(reward), terminated, truncated, info


class ActionRepeat(gymnasium.Wrapper):
    """Repeat each action ``repeat`` times; sum the rewards and ``info["cost"]`` of the repeated steps.

    Model-based agents plan over fewer, longer steps: a horizon of H actions looks ``H * repeat`` env
    steps ahead, and the dynamics model learns the effect of an action over ``repeat`` steps (OmniSafe's
    PETS-family agents use 5 on Safety-Gymnasium). The repetition stops at termination or truncation;
    the info of the last inner step is returned, with ``"cost"`` the sum and ``"repeated_steps"`` the count.
    A missing cost stays missing: over an env whose steps give no ``info["cost"]`` the returned info has no
    ``"cost"`` either (so the algorithms' missing-cost error still names the fix), and a macro step where
    only some inner steps give one raises a ``ValueError``.
    Delegated methods (``torch_reward``, ``torch_cost``) then score one macro step from its first and last
    observations: exact for a telescoping reward such as Point-Goal's distance decrease, and an indicator
    of ending the macro step inside a hazard for its cost.

    :param env: an env that follows the cost-signal contract (or gives no cost at all)
    :param repeat: number of env steps per action (>= 1)
    """

    def __init__(self, env: gymnasium.Env, repeat: int = 5) -> None:
        if int(repeat) != repeat or repeat < 1:
            raise ValueError(f"ActionRepeat needs an integer repeat >= 1, got {repeat!r}.")
        super().__init__(env)
        self.repeat = int(repeat)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env up to ``repeat`` times with the same action.

        :param action: action of the env
        :return: last observation, summed reward, terminated, truncated, last info with the summed ``"cost"``
            (absent when the inner steps give none)
        :raises ValueError: when some inner steps of the macro step give ``info["cost"]`` and others do not, or a
            cost is not a finite number
        """
        total_reward, steps = 0.0, 0
        costs: list[float] = []
        while True:
            obs, reward, terminated, truncated, info = self.env.step(action)
            total_reward += float(reward)
            if COST_KEY in info:
                costs.append(cost_from_info(info))
            steps += 1
            if terminated or truncated or steps == self.repeat:
                break
        if costs and len(costs) != steps:
            raise ValueError(
                f"ActionRepeat: {len(costs)} of the {steps} repeated steps gave info['cost'] and the others did not; "
                "the env must report the cost on every step (wrap it with CostFunctionWrapper(env, cost_fn))."
            )
        info = dict(info)
        if costs:
            info[COST_KEY] = float(sum(costs))
        info["repeated_steps"] = steps
        return obs, total_reward, terminated, truncated, info


__all__ = ["ActionRepeat", "CostFunctionWrapper", "SafetyGymnasiumAdapter", "ToSafetyGymnasium"]
