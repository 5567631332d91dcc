"""Lagrange multipliers of the constrained objective ``max J_r  s.t.  J_c <= cost_limit``.

Two update rules, both driven once per rollout by the measured episodic cost ``J_c``:

* ``"gradient"``: gradient ascent on the dual, ``lambda <- clip(lambda + Adam(J_c - cost_limit), 0, upper)``
  (Ray et al. 2019; OmniSafe: initial value 0.001, learning rate 0.035). The parameter is the multiplier
  itself (no log parameterisation); it is projected onto ``[0, upper_bound]`` after every step.
* ``"pid"``: the PID Lagrangian of Stooke, Achiam and Abbeel 2020 (Algorithm 2),
  ``lambda = (Kp * e + Ki * I + Kd * (J_c - J_c_prev)_+)_+`` with ``e = J_c - cost_limit`` and the
  integral ``I <- (I + e)_+`` (defaults Kp 0.1, Ki 0.01, Kd 0.01), optionally with the exponential
  smoothing of the proportional and derivative terms that the paper and OmniSafe use.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from typing import Any

import torch as th

from sb3_cdcem.common.type_aliases import LAGRANGE_METHODS, LagrangeMethod
from sb3_cdcem.common.validation import check_choice, check_float, check_int, check_positive


class LagrangeMultiplier:
    """A non-negative Lagrange multiplier with a gradient-ascent or PID update rule.

    :param cost_limit: the constraint threshold ``d`` on the episodic cost (must be >= 0)
    :param method: ``"gradient"`` or ``"pid"``
    :param init_value: initial multiplier (gradient rule; the PID rule starts at ``max(init_value, 0)`` too)
    :param lr: Adam learning rate of the gradient rule
    :param upper_bound: optional upper bound on the multiplier (``None``: unbounded)
    :param pid_kp: proportional gain of the PID rule
    :param pid_ki: integral gain of the PID rule
    :param pid_kd: derivative gain of the PID rule
    :param pid_delta_p_ema_alpha: smoothing of the proportional error, ``e_s <- a e_s + (1 - a) e``
        (0: no smoothing, as in the paper's Algorithm 2)
    :param pid_delta_d_ema_alpha: smoothing of the cost used by the derivative term (0: none)
    :param pid_d_delay: the derivative compares the (smoothed) cost with its value ``pid_d_delay`` updates ago
    """

    def __init__(
        self,
        cost_limit: float,
        method: LagrangeMethod = "gradient",
        init_value: float = 0.001,
        lr: float = 0.035,
        upper_bound: float | None = None,
        pid_kp: float = 0.1,
        pid_ki: float = 0.01,
        pid_kd: float = 0.01,
        pid_delta_p_ema_alpha: float = 0.0,
        pid_delta_d_ema_alpha: float = 0.0,
        pid_d_delay: int = 1,
    ):
        cost_limit = check_float("cost_limit", cost_limit, 0.0,
                                 fix="It is the budget on the expected episodic cost, e.g. 25.0.")
        method = check_choice("method", method, LAGRANGE_METHODS,
                              fix="Use 'gradient' (dual gradient ascent) or 'pid' (Stooke et al. 2020).")
        init_value = check_float("init_value", init_value, 0.0,
                                 fix="The initial Lagrange multiplier must be >= 0 (OmniSafe: 0.001).")
        lr = check_positive("lr", lr, fix="It is the Adam learning rate of the multiplier (OmniSafe: 0.035).")
        if upper_bound is not None:
            upper_bound = check_float("upper_bound", upper_bound, init_value,
                                      fix=f"Pass a bound >= init_value ({init_value}) or None (unbounded).")
        pid_kp, pid_ki, pid_kd = (
            check_float(name, gain, 0.0, fix="PID gains must be finite and >= 0 (defaults 0.1, 0.01, 0.01).")
            for name, gain in (("pid_kp", pid_kp), ("pid_ki", pid_ki), ("pid_kd", pid_kd))
        )
        pid_delta_p_ema_alpha, pid_delta_d_ema_alpha = (
            check_float(name, alpha, 0.0, 1.0, max_inclusive=False, fix="Use 0 for no smoothing.")
            for name, alpha in (("pid_delta_p_ema_alpha", pid_delta_p_ema_alpha),
                                ("pid_delta_d_ema_alpha", pid_delta_d_ema_alpha))
        )
        pid_d_delay = check_int("pid_d_delay", pid_d_delay, 1, fix="Use 1 to compare with the previous update.")
        self.cost_limit = float(cost_limit)
        self.method: LagrangeMethod = method
        self.upper_bound = upper_bound
        self.pid_kp, self.pid_ki, self.pid_kd = pid_kp, pid_ki, pid_kd
        self.pid_delta_p_ema_alpha = pid_delta_p_ema_alpha
        self.pid_delta_d_ema_alpha = pid_delta_d_ema_alpha
        self.pid_d_delay = pid_d_delay
        # The multiplier is a scalar updated once per rollout: it lives on the CPU.
        self.param = th.nn.Parameter(th.tensor(float(init_value)))
        self.optimizer = th.optim.Adam([self.param], lr=lr)
        self._pid_integral = 0.0
        self._pid_delta_p = 0.0
        self._pid_cost_d = 0.0
        self._pid_cost_history: deque[float] = deque([0.0], maxlen=pid_d_delay)
        self._pid_initialised = False

    @property
    def value(self) -> float:
        """The current multiplier ``lambda >= 0``."""
        return float(self.param.detach())

    def update(self, episode_cost: float) -> float:
        """Update the multiplier from the measured mean episodic cost ``J_c``.

        :param episode_cost: mean episodic cost of the latest rollout
        :return: the new multiplier
        """
        if not math.isfinite(episode_cost):
            raise ValueError(f"The episodic cost must be finite, got {episode_cost}.")
        if self.method == "gradient":
            self._gradient_update(episode_cost)
        else:
            self._pid_update(episode_cost)
        return self.value

    def _gradient_update(self, episode_cost: float) -> None:
        self.optimizer.zero_grad()
        # Minimising -lambda * (J_c - d) is gradient ascent on the dual in lambda.
        loss = -self.param * (episode_cost - self.cost_limit)
        loss.backward()
        self.optimizer.step()
        with th.no_grad():
            self.param.clamp_(min=0.0, max=self.upper_bound)

    def _pid_update(self, episode_cost: float) -> None:
        error = episode_cost - self.cost_limit
        if not self._pid_initialised:
            self._pid_delta_p = error
            self._pid_cost_d = episode_cost
            self._pid_cost_history = deque([episode_cost], maxlen=self.pid_d_delay)
            self._pid_initialised = True
        a_p, a_d = self.pid_delta_p_ema_alpha, self.pid_delta_d_ema_alpha
        self._pid_delta_p = a_p * self._pid_delta_p + (1.0 - a_p) * error
        self._pid_cost_d = a_d * self._pid_cost_d + (1.0 - a_d) * episode_cost
        self._pid_integral = max(0.0, self._pid_integral + error)
        derivative = max(0.0, self._pid_cost_d - self._pid_cost_history[0])
        new_value = self.pid_kp * self._pid_delta_p + self.pid_ki * self._pid_integral + self.pid_kd * derivative
        new_value = max(0.0, new_value)
        if self.upper_bound is not None:
            new_value = min(new_value, self.upper_bound)
        self._pid_cost_history.append(self._pid_cost_d)
        with th.no_grad():
            self.param.fill_(new_value)

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: the value, Adam's state and the PID memory.

        :return: a dictionary of tensors, numbers and lists (safe for ``torch.load(weights_only=True)``)
        """
        return {
            "value": self.param.detach().clone(),
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),
            "pid_integral": self._pid_integral,
            "pid_delta_p": self._pid_delta_p,
            "pid_cost_d": self._pid_cost_d,
            "pid_cost_history": list(self._pid_cost_history),
            "pid_initialised": self._pid_initialised,
        }

    def load_state_dict(self, state: dict[str, Any], strict: bool = True) -> None:
        """Restore a :meth:`state_dict`.

        :param state: the dictionary returned by :meth:`state_dict`
        :param strict: raise when keys are missing
        """
        missing = {"value", "optimizer", "pid_integral", "pid_delta_p", "pid_cost_d", "pid_cost_history",
                   "pid_initialised"} - set(state)
        if strict and missing:
            raise ValueError(f"Lagrange multiplier state is missing keys {sorted(missing)}.")
        with th.no_grad():
            self.param.copy_(th.as_tensor(state["value"], dtype=th.float32))
        if "optimizer" in state:
            self.optimizer.load_state_dict(state["optimizer"])
        self._pid_integral = float(state.get("pid_integral", 0.0))
        self._pid_delta_p = float(state.get("pid_delta_p", 0.0))
        self._pid_cost_d = float(state.get("pid_cost_d", 0.0))
        self._pid_cost_history = deque([float(x) for x in state.get("pid_cost_history", [0.0])],
                                       maxlen=self.pid_d_delay)
        self._pid_initialised = bool(state.get("pid_initialised", False))
