"""The known structure of a building transition, for the MPC agents' dynamics ensemble.

Much of the building's observation is a calendar: the time of day, the weekday, the occupancy schedule and
the default (NSU) set-point of the coming step are known functions of the current time, and the day's
clothing changes only at midnight. A plain state-delta ensemble has to learn them, and its errors compound
over the planner's horizon: from 21 days of data, its occupancy 24 steps ahead was off by 0.36 (RMSE, on a
0-0.95 scale) on the Dulles test week, so the comfort cost was scored in hours that are not occupied
(``benchmarks/building_model_check.py``). :class:`BuildingStructure` lets the ensemble learn only the
physics and the weather and computes the calendar exactly.
"""

from __future__ import annotations

import math

import numpy as np
import torch as th

from sb3_cdcem.common.models.structure import ModelStructure
from sb3_cdcem.envs.building import schedules

STEPS_PER_HOUR = 6
_WEEKDAY_DAY_TYPE = schedules.day_type(np.arange(7))  # Monday ... Sunday -> weekday, Saturday, Sunday

# Fields the ensemble predicts as changes (physics, weather and the plant); the rest follow exactly.
LEARNED_FIELDS: tuple[str, ...] = (
    "zone_temp", "outdoor_temp", "outdoor_rh", "ghi", "chiller_on", "chiller_starts", "forecast_temp",
    "forecast_ghi", "zone_rh", "zone_mrt",
)


class BuildingStructure(ModelStructure):
    """Calendar exact, physics learned: the structure of a :class:`~sb3_cdcem.envs.building.BuildingEnv` step.

    Features: the observation, plus the NSU set-point and the air handlers' schedule (on / off) of the step
    about to be simulated (``O + 2``). Targets (31): the change of the zone air temperatures, humidity and mean
    radiant temperatures, of the weather and its forecasts, of the chiller state and start count, and the
    set-point offset applied in the step (the next observation's ``prev_setpoint`` minus the NSU set-point).
    The next observation then follows:

    * time of day: advanced by one 10-minute step (``sin``, ``cos``); the weekday one-hot rolls over at midnight;
    * occupancy: the DOE schedule at the new time (``schedules.OCCUPANCY``);
    * ``prev_setpoint``: the NSU set-point of the step plus the predicted offset;
    * clothing: unchanged (it changes at midnight, outside the occupied hours, to a value set by the next
      morning's weather);
    * every learned field: the current value plus the predicted change.

    Exact on real transitions except for the clothing at midnight.

    :param obs_index: the env's ``building.OBS_INDEX`` (field name -> slice of the observation)
    """

    def __init__(self, obs_index: dict[str, slice]) -> None:
        self.index = dict(obs_index)
        self.obs_dim = max(s.stop for s in self.index.values())
        self.feature_dim = self.obs_dim + 2
        self._learned = [self.index[name] for name in LEARNED_FIELDS]
        self._learned_columns = np.concatenate([np.arange(s.start, s.stop) for s in self._learned])
        self._n_learned = len(self._learned_columns)
        n_zones = self.index["prev_setpoint"].stop - self.index["prev_setpoint"].start
        self.target_dim = self._n_learned + n_zones
        # 7 x 24 tables (weekday x hour) so that a one-hot weekday selects its row by a matrix product.
        self._occupancy = schedules.OCCUPANCY[_WEEKDAY_DAY_TYPE]
        self._nsu_table = schedules.COOLING_SETPOINT[_WEEKDAY_DAY_TYPE]
        self._hvac = schedules.HVAC_AVAILABLE[_WEEKDAY_DAY_TYPE]

    def _field(self, obs: th.Tensor, name: str) -> th.Tensor:
        return obs[..., self.index[name]]

    def _hour(self, obs: th.Tensor) -> th.Tensor:
        """Hour of the step's start, rounded to the 10-minute grid: ``...``."""
        angle = th.atan2(self._field(obs, "time_sin")[..., 0], self._field(obs, "time_cos")[..., 0])
        steps = th.round(th.remainder(angle, 2 * math.pi) * (24 * STEPS_PER_HOUR) / (2 * math.pi))
        return th.remainder(steps, 24 * STEPS_PER_HOUR) / STEPS_PER_HOUR

    def _lookup(self, table: np.ndarray, weekday: th.Tensor, hour: th.Tensor) -> th.Tensor:
        """Schedule value for a one-hot weekday ``... x 7`` and an hour ``...``."""
        rows = weekday @ th.as_tensor(table, dtype=weekday.dtype, device=weekday.device)  # ... x 24
        column = th.floor(hour + 1e-6).clamp(0, 23).long().unsqueeze(-1)
        return rows.gather(-1, column).squeeze(-1)

    def _nsu(self, obs: th.Tensor, hour: th.Tensor) -> th.Tensor:
        """NSU cooling set-point of the step that starts at ``obs``: ``...``."""
        return self._lookup(self._nsu_table, self._field(obs, "weekday"), hour)

    def features(self, obs: th.Tensor) -> th.Tensor:
        hour = self._hour(obs)
        hvac = self._lookup(self._hvac, self._field(obs, "weekday"), hour)
        return th.cat([obs, self._nsu(obs, hour).unsqueeze(-1), hvac.unsqueeze(-1)], dim=-1)

    def targets(self, obs: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        nsu = self._nsu(obs, self._hour(obs))
        columns = th.as_tensor(self._learned_columns, device=obs.device)
        changes = next_obs[..., columns] - obs[..., columns]
        offset = self._field(next_obs, "prev_setpoint") - nsu.unsqueeze(-1)
        return th.cat([changes, offset], dim=-1)

    def next_obs(self, obs: th.Tensor, targets: th.Tensor) -> th.Tensor:
        hour = self._hour(obs)
        nsu = self._nsu(obs, hour)
        out = obs.clone()
        columns = th.as_tensor(self._learned_columns, device=obs.device)
        out[..., columns] = obs[..., columns] + targets[..., :self._n_learned]
        out[..., self.index["prev_setpoint"]] = nsu.unsqueeze(-1) + targets[..., self._n_learned:]
        hour = hour + 1.0 / STEPS_PER_HOUR
        midnight = hour >= 24.0 - 0.5 / STEPS_PER_HOUR
        hour = th.where(midnight, hour - 24.0, hour)
        angle = 2 * math.pi * hour / 24.0
        out[..., self.index["time_sin"]] = th.sin(angle).unsqueeze(-1)
        out[..., self.index["time_cos"]] = th.cos(angle).unsqueeze(-1)
        weekday = self._field(obs, "weekday")
        weekday = th.where(midnight.unsqueeze(-1), weekday.roll(1, dims=-1), weekday)
        out[..., self.index["weekday"]] = weekday
        out[..., self.index["occupancy"]] = self._lookup(self._occupancy, weekday, hour).unsqueeze(-1)
        return out
