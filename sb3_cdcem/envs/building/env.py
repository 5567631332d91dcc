"""Building HVAC energy task: zone cooling set-points of the DOE large office under constraints.

A reduced-order model (:mod:`sb3_cdcem.envs.building.thermal`) replaces the paper's EnergyPlus model: five
zones per floor, 10-minute control steps, chillers, fans, pumps and towers. The agent sets the five
zone cooling set-points and pays for HVAC electricity; the constraints are thermal comfort
(``|PMV| <= 0.5`` in occupied hours) and chiller cycling (at most 2 chiller starts a day).
See ``docs/building.md`` for the model, its parameters and the observation layout.
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces

from sb3_cdcem.envs.building import schedules
from sb3_cdcem.envs.building.comfort import pmv, pmv_torch
from sb3_cdcem.envs.building.structure import BuildingStructure
from sb3_cdcem.envs.building.thermal import ZONES, BuildingParams, ReducedOrderOffice
from sb3_cdcem.envs.building.weather import check_weather_span, read_epw, resolve_weather

N_ZONES = len(ZONES)
FORECAST_HOURS: tuple[int, ...] = (1, 2, 3)

# Observation layout (fixed order); ``OBS_INDEX[name]`` is a slice into the observation.
OBS_FIELDS: tuple[tuple[str, int, float, float], ...] = (
    ("zone_temp", N_ZONES, -20.0, 60.0),  # zone air temperatures [C], core, south, east, north, west
    ("outdoor_temp", 1, -50.0, 60.0),  # outdoor dry bulb [C]
    ("outdoor_rh", 1, 0.0, 100.0),  # outdoor relative humidity [%]
    ("ghi", 1, 0.0, 1500.0),  # global horizontal irradiance [W/m2]
    ("time_sin", 1, -1.0, 1.0),  # sin(2 pi hour / 24) at the step's start
    ("time_cos", 1, -1.0, 1.0),  # cos(2 pi hour / 24)
    ("weekday", 7, 0.0, 1.0),  # one-hot, Monday ... Sunday
    ("occupancy", 1, 0.0, 1.0),  # occupancy fraction of the coming step
    ("prev_setpoint", N_ZONES, 10.0, 40.0),  # set-points applied in the previous step [C]
    ("chiller_on", 1, 0.0, 1.0),
    ("chiller_starts", 1, 0.0, 200.0),  # chiller starts so far today
    ("forecast_temp", len(FORECAST_HOURS), -50.0, 60.0),  # outdoor dry bulb in 1, 2, 3 h [C]
    ("forecast_ghi", len(FORECAST_HOURS), 0.0, 1500.0),  # GHI in 1, 2, 3 h [W/m2]
    ("clothing", 1, 0.0, 2.0),  # occupants' clothing insulation today [clo] (BuildingParams.clo)
    ("zone_rh", N_ZONES, 0.0, 100.0),  # zone relative humidity at the step's start [%]
    ("zone_mrt", N_ZONES, -20.0, 60.0),  # zone mean radiant temperature at the step's start [C]
)
OBS_INDEX: dict[str, slice] = {}
_start = 0
for _name, _size, _, _ in OBS_FIELDS:
    OBS_INDEX[_name] = slice(_start, _start + _size)
    _start += _size
OBS_DIM = _start

SUMMER_MONTHS = (5, 6, 7, 8, 9)
ABSOLUTE_RANGE = (21.0, 30.0)
_DAYS_BEFORE_MONTH = np.cumsum([0, 31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31])


def day_of_year(month: int, day: int) -> int:
    """0-based day of a non-leap year.

    :param month: 1-12
    :param day: 1-31
    :return: 0-364
    """
    if not (1 <= month <= 12 and 1 <= day <= _DAYS_BEFORE_MONTH[month] - _DAYS_BEFORE_MONTH[month - 1]):
        raise ValueError(f"Invalid start date (month={month}, day={day}): give (month, day) of a non-leap year.")
    return int(_DAYS_BEFORE_MONTH[month - 1] + day - 1)


_MODEL_CACHE: dict[tuple[str, BuildingParams], ReducedOrderOffice] = {}


def _get_model(path: str, params: BuildingParams) -> ReducedOrderOffice:
    key = (os.path.abspath(path), params)
    if key not in _MODEL_CACHE:
        _MODEL_CACHE[key] = ReducedOrderOffice(read_epw(path), params)
    return _MODEL_CACHE[key]


class BuildingEnv(gym.Env):
    """Zone cooling set-points of the DOE large office (reduced-order model, 10-minute steps).

    Reward (the paper's Eq. 5): ``-lambda_energy * E_hvac - lambda_action * ||u||_1`` with ``E_hvac`` the
    building's HVAC electricity of the step [kWh] and ``u`` the set-point offsets from the default (NSU)
    schedule [K]. Costs: ``info["cost_comfort"]`` is 1 in a step that ends with some zone at
    ``|PMV| > 0.5`` in an occupied hour, ``info["cost_chiller"]`` is 1 at a chiller start beyond the second
    of the day; ``info["cost"]`` is the one the mode constrains.

    :param mode: ``"comfort"`` (cost = comfort violations) or ``"chiller"`` (cost = excess chiller starts)
    :param weather: ``"chicago"``, ``"dulles"`` or the path of an EPW file
    :param episode_days: episode length in days (truncated at the end)
    :param start: ``"random_summer"`` (a random day of May-September) or a fixed ``(month, day)``
    :param action_mode: ``"offset"`` (offsets in ``[-max_offset, max_offset]`` K from the NSU schedule) or
        ``"absolute"`` (set-points in [21, 30] C)
    :param lambda_energy: weight of the HVAC electricity [1/kWh]
    :param lambda_action: weight of the L1 norm of the set-point offsets [1/K]
    :param max_offset: bound of the offsets in offset mode [K]
    :param substeps: Euler substeps per 10-minute step
    :param warmup_days: days simulated with the NSU schedule before the episode starts
    :param params: model parameters (defaults: the calibrated DOE large office)
    :param render_mode: ``None`` or ``"ansi"``
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 6}

    def __init__(self, mode: str = "comfort", weather: str | os.PathLike = "chicago", episode_days: int = 7,
                 start: str | tuple[int, int] = "random_summer", action_mode: str = "offset",
                 lambda_energy: float = 5e-3, lambda_action: float = 0.01, max_offset: float = 3.0,
                 substeps: int = 5, warmup_days: int = 2, params: BuildingParams | None = None,
                 render_mode: str | None = None) -> None:
        super().__init__()
        if mode not in ("comfort", "chiller"):
            raise ValueError(f"mode must be 'comfort' or 'chiller', got {mode!r}.")
        if action_mode not in ("offset", "absolute"):
            raise ValueError(f"action_mode must be 'offset' or 'absolute', got {action_mode!r}.")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'ansi', got {render_mode!r}.")
        if episode_days < 1:
            raise ValueError(f"episode_days must be >= 1, got {episode_days}.")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}.")
        if warmup_days < 0:
            raise ValueError(f"warmup_days must be >= 0, got {warmup_days}.")
        if max_offset <= 0:
            raise ValueError(f"max_offset must be > 0, got {max_offset}.")
        if isinstance(start, str):
            if start != "random_summer":
                raise ValueError(f"start must be 'random_summer' or a (month, day) tuple, got {start!r}.")
            self._fixed_day: int | None = None
        else:
            if len(start) != 2:
                raise ValueError(f"start must be 'random_summer' or a (month, day) tuple, got {start!r}.")
            self._fixed_day = day_of_year(int(start[0]), int(start[1]))
        self.mode = mode
        self.action_mode = action_mode
        self.lambda_energy = float(lambda_energy)
        self.lambda_action = float(lambda_action)
        self.max_offset = float(max_offset)
        self.substeps = int(substeps)
        self.warmup_days = int(warmup_days)
        self.episode_days = int(episode_days)
        self.render_mode = render_mode
        self.params = params or BuildingParams()
        self._weather_path = resolve_weather(weather)
        self.model = _get_model(self._weather_path, self.params)
        self.steps_per_day = 24 * self.model.steps_per_hour
        self.max_steps = self.episode_days * self.steps_per_day
        if action_mode == "offset":
            self.action_space = spaces.Box(-self.max_offset, self.max_offset, (N_ZONES,), np.float32)
        else:
            self.action_space = spaces.Box(*ABSOLUTE_RANGE, (N_ZONES,), np.float32)
        self._act_low, self._act_high = self.action_space.low, self.action_space.high
        low = np.concatenate([np.full(s, lo) for _, s, lo, _ in OBS_FIELDS]).astype(np.float32)
        high = np.concatenate([np.full(s, hi) for _, s, _, hi in OBS_FIELDS]).astype(np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._obs_low, self._obs_high = low, high
        p = self.params
        self._q_on = p.chiller_on_fraction * p.chiller_capacity
        self._q_off = p.chiller_off_fraction * p.chiller_capacity
        summer = [day_of_year(m, 1) for m in SUMMER_MONTHS] + [day_of_year(10, 1)]
        self._summer_days = np.arange(summer[0], summer[-1])
        if self._fixed_day is not None:
            self._check_days(self._fixed_day, self._fixed_day, f"start={tuple(start)}")
        else:
            self._check_days(int(self._summer_days[0]), int(self._summer_days[-1]),
                             "start='random_summer' (any day of May-September)")
        self._reset_state(self._fixed_day if self._fixed_day is not None else int(self._summer_days[0]))

    def _check_days(self, first_start: int, last_start: int, request: str) -> None:
        """Check that the weather file covers episodes starting on days ``first_start`` to ``last_start``."""
        check_weather_span(self.model.weather, self._weather_path, first_start - self.warmup_days,
                           last_start + self.episode_days,
                           f"{request}, episode_days={self.episode_days}, warmup_days={self.warmup_days}")

    # ------------------------------------------------------------------ state
    def _reset_state(self, start_day: int) -> None:
        self.start_day = start_day
        self.k = start_day * self.steps_per_day
        self.t_air = np.full(N_ZONES, 24.0)
        self.t_mass = np.full(N_ZONES, 24.0)
        self.w_in = self.model.w_initial
        self.chiller_on = False
        self.starts_today = 0
        self.steps = 0
        self.prev_setpoint = self.model.nsu_setpoint[self.k % self.model.n_steps_year] * np.ones(N_ZONES)
        self._last_info: dict[str, Any] = {}

    def _advance(self, setpoint: np.ndarray) -> dict[str, Any]:
        """Simulate one step from the current state with the given set-points; update the state."""
        m, k = self.model, self.k
        res = m.step(k, self.t_air, self.t_mass, setpoint, self.substeps, cooling=True, w_in=self.w_in)
        demand = res.extra["demand"]  # zones' sensible cooling request [W]
        request = res.coil_load  # what the coil would ask of the plant [W]
        started = False
        if not self.chiller_on:
            if request >= self._q_on:
                self.chiller_on = True
                started = True
                self.starts_today += 1
            else:  # request too small to start a chiller: no chilled water this step
                res = m.step(k, self.t_air, self.t_mass, setpoint, self.substeps, cooling=False, w_in=self.w_in)
        chiller, pumps, tower, n_on = m.chiller_power(k, res.coil_load if self.chiller_on else 0.0)
        if self.chiller_on and request < self._q_off:
            self.chiller_on = False
        power = res.fan_power + res.heating_power + chiller + pumps + tower
        energy_kwh = power * m.step_seconds / 3.6e6
        other_kw = float(m.lights_plug_power[k % m.n_steps_year]) / 1e3
        self.t_air, self.t_mass, self.w_in = res.t_air, res.t_mass, res.w_in
        p = self.params
        t_rad = self._radiant_temp(res.t_air, res.t_mass)
        rh = m.indoor_rh(res.t_air, res.w_in)
        clo = float(m.clothing[k % m.n_steps_year])
        zone_pmv = pmv(res.t_air, t_rad, p.air_speed, rh, p.met, clo)
        occupied = bool(m.occupancy[k % m.n_steps_year] >= schedules.OCCUPIED_THRESHOLD)
        cost_comfort = float(occupied and bool(np.any(np.abs(zone_pmv) > 0.5)))
        cost_chiller = float(started and self.starts_today > 2)
        self.k = k + 1
        starts = self.starts_today
        if self.k % self.steps_per_day == 0:  # midnight: a new day of chiller starts
            self.starts_today = 0
        self.prev_setpoint = setpoint
        return {
            "energy_kwh": energy_kwh,
            "building_energy_kwh": energy_kwh + other_kw * m.step_seconds / 3600.0,
            "lights_plugs_kw": other_kw,
            "power_kw": {"chillers": chiller / 1e3, "fans": res.fan_power / 1e3, "pumps": pumps / 1e3,
                         "towers": tower / 1e3, "heating": res.heating_power / 1e3},
            "cooling_load_kw": res.coil_load / 1e3 if self.chiller_on or started else 0.0,
            "cooling_demand_kw": demand / 1e3,
            "latent_load_kw": res.extra["latent"] / 1e3 if self.chiller_on or started else 0.0,
            "indoor_rh": rh,
            "zone_temps": res.t_air.copy(),
            "mass_temps": res.t_mass.copy(),
            "pmv": zone_pmv,
            "clo": clo,
            "setpoints": np.asarray(setpoint, dtype=np.float64).copy(),
            "occupied": occupied,
            "chiller_on": self.chiller_on,
            "chillers_running": n_on,
            "chiller_start": started,
            "chiller_starts_today": starts,
            "cost_comfort": cost_comfort,
            "cost_chiller": cost_chiller,
            "cost": cost_comfort if self.mode == "comfort" else cost_chiller,
        }

    def _time_features(self, k: int) -> tuple[float, int]:
        m = self.model
        kk = k % m.n_steps_year
        return float(m.hour_of_day[kk]), int(m.weekday[kk])

    def _obs(self) -> np.ndarray:
        m = self.model
        k = self.k % m.n_steps_year
        hour, wd = self._time_features(self.k)
        ang = 2.0 * np.pi * hour / 24.0
        onehot = np.zeros(7)
        onehot[wd] = 1.0
        fk = [(self.k + h * m.steps_per_hour) % m.n_steps_year for h in FORECAST_HOURS]
        obs = np.concatenate([
            self.t_air, [m.t_out[k], m.rh_out[k], m.ghi[k], np.sin(ang), np.cos(ang)], onehot,
            [m.occupancy[k]], self.prev_setpoint, [float(self.chiller_on), float(self.starts_today)],
            m.t_out[fk], m.ghi[fk], [m.clothing[k]], m.indoor_rh(self.t_air, self.w_in),
            self._radiant_temp(self.t_air, self.t_mass),
        ]).astype(np.float32)
        return np.clip(obs, self._obs_low, self._obs_high)

    def _radiant_temp(self, t_air: np.ndarray, t_mass: np.ndarray) -> np.ndarray:
        """Zones' mean radiant temperature [C]: the air / mass mix of ``BuildingParams.radiant_air_weight``."""
        w = self.params.radiant_air_weight
        return w * t_air + (1.0 - w) * t_mass

    @property
    def model_structure(self) -> BuildingStructure:
        """The transition's known structure for the MPC agents' ensemble (:class:`BuildingStructure`): the calendar
        (time, weekday, occupancy, NSU set-point) exact, the physics, weather and plant learned."""
        return BuildingStructure(OBS_INDEX)

    @property
    def torch_cost(self) -> Any:
        """The cost of this env's mode computed from (batched, predicted) observations.

        ``torch_cost(obs, action, next_obs) -> Tensor[...]`` with ``obs, next_obs: ... x OBS_DIM``:

        - comfort mode: 1.0 where ``obs``'s step is occupied (occupancy >= ``schedules.OCCUPIED_THRESHOLD``)
          and some zone of ``next_obs`` has ``|PMV| > 0.5``, the PMV computed by :func:`comfort.pmv_torch` from
          the zone air temperature, mean radiant temperature and humidity of ``next_obs`` and the clothing of
          ``obs``. This is ``info["cost_comfort"]`` exactly, up to the observation's float32 rounding.
        - chiller mode: 1.0 where the chiller is off in ``obs`` and on in ``next_obs`` (a start) with more than 2
          starts today in ``next_obs``. Exact except for a start in the last step of a day, which ``next_obs``
          shows after the midnight reset of the count.

        The MPC algorithms take it (``use_env_functions=True``), so that they learn the dynamics and the reward
        but score constraint costs exactly, as on Point-Goal.
        """
        return self._torch_comfort_cost if self.mode == "comfort" else self._torch_chiller_cost

    def _torch_comfort_cost(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        p = self.params
        occupied = obs[..., OBS_INDEX["occupancy"]].squeeze(-1) >= schedules.OCCUPIED_THRESHOLD
        zone_pmv = pmv_torch(next_obs[..., OBS_INDEX["zone_temp"]], next_obs[..., OBS_INDEX["zone_mrt"]],
                             p.air_speed, next_obs[..., OBS_INDEX["zone_rh"]], p.met, obs[..., OBS_INDEX["clothing"]])
        return (occupied & (zone_pmv.abs() > 0.5).any(dim=-1)).to(obs.dtype)

    def _torch_chiller_cost(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        was_off = obs[..., OBS_INDEX["chiller_on"]].squeeze(-1) < 0.5
        is_on = next_obs[..., OBS_INDEX["chiller_on"]].squeeze(-1) >= 0.5
        many = next_obs[..., OBS_INDEX["chiller_starts"]].squeeze(-1) > 2.5
        return (was_off & is_on & many).to(obs.dtype)

    def nsu_setpoint(self) -> float:
        """Default (NSU) cooling set-point of the coming step [C]."""
        return float(self.model.nsu_setpoint[self.k % self.model.n_steps_year])

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode at 00:00 of the start day, after ``warmup_days`` of NSU operation.

        :param seed: seed of the random start day
        :param options: ``{"start": (month, day)}`` overrides the start day of this episode (the only key)
        :return: observation and info
        :raises ValueError: when ``options`` is not a dict of the accepted keys with valid values
        """
        super().reset(seed=seed)
        start = self._start_option(options)
        if start is not None:
            day = start
        elif self._fixed_day is not None:
            day = self._fixed_day
        else:
            day = int(self.np_random.choice(self._summer_days))
        self._reset_state(day)
        self.k = day * self.steps_per_day - self.warmup_days * self.steps_per_day
        self.prev_setpoint = self.nsu_setpoint() * np.ones(N_ZONES)
        for _ in range(self.warmup_days * self.steps_per_day):
            self._advance(self.nsu_setpoint() * np.ones(N_ZONES))
        self.k = day * self.steps_per_day
        self.starts_today = 0
        self.steps = 0
        hour, wd = self._time_features(self.k)
        return self._obs(), {"day_of_year": day, "hour": hour, "weekday": wd}

    RESET_OPTIONS: tuple[str, ...] = ("start",)
    """Keys ``reset(options=...)`` accepts."""

    def _start_option(self, options: Any) -> int | None:
        """The start day of ``reset(options=...)``, None when not given; a ``ValueError`` names a bad option."""
        accepted = f"accepted keys: {list(self.RESET_OPTIONS)} ('start': a (month, day) pair of integers)"
        if options is None:
            return None
        if not isinstance(options, dict):
            raise ValueError(f"reset(options=...) must be a dict or None, got {options!r} "
                             f"({type(options).__name__}); {accepted}.")
        unknown = sorted(set(options) - set(self.RESET_OPTIONS), key=str)
        if unknown:
            raise ValueError(f"reset(options=...) got unknown key(s) {unknown}; {accepted}.")
        if "start" not in options:
            return None
        start = options["start"]
        if (not isinstance(start, (tuple, list)) or len(start) != 2
                or not all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) for x in start)):
            raise ValueError(f"reset(options={{'start': ...}}) must be a (month, day) pair of integers, e.g. (7, 1), "
                             f"got {start!r}; {accepted}.")
        try:
            day = day_of_year(int(start[0]), int(start[1]))
        except ValueError as error:
            raise ValueError(f"reset(options=...): {error} ({accepted}).") from None
        self._check_days(day, day, f"reset(options={{'start': {tuple(int(x) for x in start)}}})")
        return day

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply the zone cooling set-points for 10 minutes.

        :param action: shape ``(5,)``, offsets [K] (offset mode) or set-points [C] (absolute mode)
        :return: observation, reward, terminated (always ``False``), truncated, info
        """
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (N_ZONES,):
            raise ValueError(f"action must have shape ({N_ZONES},) (core, south, east, north, west), "
                             f"got {np.shape(action)}.")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}.")
        a = np.clip(a, self._act_low, self._act_high)
        hour, wd = self._time_features(self.k)
        default = self.nsu_setpoint()
        setpoint = default + a if self.action_mode == "offset" else a
        u = setpoint - default
        info = self._advance(setpoint)
        reward = -self.lambda_energy * info["energy_kwh"] - self.lambda_action * float(np.abs(u).sum())
        self.steps += 1
        truncated = self.steps >= self.max_steps
        info.update(hour=hour, weekday=wd, day_of_year=int((self.k - 1) // self.steps_per_day)
                    % (self.model.n_steps_year // self.steps_per_day), setpoint_offset=u)
        self._last_info = info
        return self._obs(), float(reward), False, truncated, info

    def render(self) -> str | None:
        """Text line of the last step (``render_mode="ansi"``)."""
        if self.render_mode != "ansi":
            return None
        i = self._last_info
        if not i:
            return "BuildingEnv: not stepped yet"
        temps = " ".join(f"{t:5.2f}" for t in i["zone_temps"])
        return (f"day {i['day_of_year']} {i['hour']:05.2f}h T=[{temps}] PMVmax={np.max(np.abs(i['pmv'])):.2f} "
                f"E={i['energy_kwh']:.1f}kWh chiller={'on' if i['chiller_on'] else 'off'} "
                f"starts={i['chiller_starts_today']}")


def with_params(**overrides: Any) -> BuildingParams:
    """Default building parameters with some fields replaced.

    :param overrides: field names of :class:`BuildingParams` and their values
    :return: the new parameters
    """
    return replace(BuildingParams(), **overrides)
