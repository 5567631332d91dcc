"""Rule-based set-point controllers of the building task, with an SB3-like ``predict``.

:class:`NSUController` is the paper's baseline (the default schedule); :class:`FlatSetpointController` and
:class:`BangBangController` bracket it (one set-point all day; hysteresis on the warmest zone).
"""

from __future__ import annotations

import numpy as np

from sb3_cdcem.envs.building import schedules
from sb3_cdcem.envs.building.env import ABSOLUTE_RANGE, N_ZONES, OBS_DIM, OBS_INDEX


def _time_from_obs(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hour of day and weekday from observations, shapes ``B x OBS_DIM`` -> ``(B,)``, ``(B,)``."""
    ang = np.arctan2(obs[:, OBS_INDEX["time_sin"]][:, 0], obs[:, OBS_INDEX["time_cos"]][:, 0])
    hour = np.round((ang % (2 * np.pi)) * 24.0 / (2 * np.pi) * 6.0) / 6.0 % 24.0
    weekday = np.argmax(obs[:, OBS_INDEX["weekday"]], axis=1)
    return hour, weekday


class _SetpointController:
    """Base of the rule-based controllers: an SB3-like ``predict`` from set-points [C]."""

    def __init__(self, action_mode: str = "offset", max_offset: float = 3.0) -> None:
        if action_mode not in ("offset", "absolute"):
            raise ValueError(f"action_mode must be 'offset' or 'absolute', got {action_mode!r}.")
        self.action_mode = action_mode
        self.max_offset = max_offset

    def _setpoints(self, obs: np.ndarray, state: np.ndarray | None, episode_start: np.ndarray | None
                   ) -> tuple[np.ndarray, np.ndarray | None]:
        raise NotImplementedError

    def predict(self, observation: np.ndarray, state: np.ndarray | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, np.ndarray | None]:
        """Actions for a batch of observations, like ``stable_baselines3`` models.

        :param observation: shape ``(OBS_DIM,)`` or ``B x OBS_DIM``
        :param state: controller state (bang-bang: cooling flags, shape ``(B,)``)
        :param episode_start: shape ``(B,)``, resets the state where true
        :param deterministic: ignored (the controllers are deterministic)
        :return: actions ``B x 5`` (or ``(5,)`` for one observation) and the new state
        """
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        obs = np.atleast_2d(obs)
        if obs.shape[1] != OBS_DIM:
            raise ValueError(f"observation must have {OBS_DIM} features (BuildingEnv), got shape {obs.shape}.")
        sp, state = self._setpoints(obs, state, episode_start)
        if self.action_mode == "offset":
            hour, wd = _time_from_obs(obs)
            act = np.clip(sp - schedules.nsu_setpoint(wd, hour)[:, None], -self.max_offset, self.max_offset)
        else:
            act = np.clip(sp, *ABSOLUTE_RANGE)
        act = act.astype(np.float32)
        return (act[0] if single else act), state


class NSUController(_SetpointController):
    """The default schedule: 24.0 C in occupied hours, 26.7 C night set-up (offset 0 in offset mode)."""

    def _setpoints(self, obs: np.ndarray, state: np.ndarray | None, episode_start: np.ndarray | None
                   ) -> tuple[np.ndarray, np.ndarray | None]:
        hour, wd = _time_from_obs(obs)
        return np.repeat(schedules.nsu_setpoint(wd, hour)[:, None], N_ZONES, axis=1), None


class FlatSetpointController(_SetpointController):
    """The same set-point every hour of every day (clipped to the action bounds).

    :param setpoint: cooling set-point [C]
    """

    def __init__(self, setpoint: float = 26.7, action_mode: str = "offset", max_offset: float = 3.0) -> None:
        super().__init__(action_mode, max_offset)
        self.setpoint = float(setpoint)

    def _setpoints(self, obs: np.ndarray, state: np.ndarray | None, episode_start: np.ndarray | None
                   ) -> tuple[np.ndarray, np.ndarray | None]:
        return np.full((obs.shape[0], N_ZONES), self.setpoint), None


class BangBangController(_SetpointController):
    """Hysteresis control on the warmest zone: cool hard above ``t_high``, switch off below ``t_low``.

    While cooling, every set-point is ``cool_setpoint``; while off, ``off_setpoint``.

    :param t_high: warmest zone temperature that starts cooling [C]
    :param t_low: warmest zone temperature that stops cooling [C]
    :param cool_setpoint: set-point while cooling [C]
    :param off_setpoint: set-point while off [C]
    """

    def __init__(self, t_high: float = 25.5, t_low: float = 23.5, cool_setpoint: float = 21.0,
                 off_setpoint: float = 29.0, action_mode: str = "offset", max_offset: float = 3.0) -> None:
        super().__init__(action_mode, max_offset)
        if t_low >= t_high:
            raise ValueError(f"BangBangController needs t_low < t_high, got {t_low} and {t_high}.")
        self.t_high, self.t_low = t_high, t_low
        self.cool_setpoint, self.off_setpoint = cool_setpoint, off_setpoint

    def _setpoints(self, obs: np.ndarray, state: np.ndarray | None, episode_start: np.ndarray | None
                   ) -> tuple[np.ndarray, np.ndarray | None]:
        b = obs.shape[0]
        cooling = np.zeros(b, dtype=bool) if state is None else np.asarray(state, dtype=bool).copy()
        if episode_start is not None:
            cooling &= ~np.asarray(episode_start, dtype=bool)
        t_max = obs[:, OBS_INDEX["zone_temp"]].max(axis=1)
        cooling = np.where(t_max > self.t_high, True, np.where(t_max < self.t_low, False, cooling))
        sp = np.where(cooling[:, None], self.cool_setpoint, self.off_setpoint) * np.ones((b, N_ZONES))
        return sp, cooling
