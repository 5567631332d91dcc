"""EnergyPlus weather (EPW) files, solar position and irradiance on vertical facades.

An EPW file has 8 header lines and one row per hour (8760 for a full year) of 35 comma-separated
fields. The fields read here (0-based): dry bulb 6 [C], dew point 7 [C], relative humidity 8 [%],
station pressure 9 [Pa], global horizontal radiation 13, direct normal radiation 14 and diffuse
horizontal radiation 15 [Wh/m2 over the hour ending at the row's time], wind direction 20 [deg]
and wind speed 21 [m/s]. The header's ``LOCATION`` line gives latitude, longitude and time zone,
its ``DATA PERIODS`` line the weekday of the first day.
"""

from __future__ import annotations

import gzip
import os
from dataclasses import dataclass
from importlib import resources

import numpy as np

WEATHER_FILES: dict[str, str] = {
    "chicago": "USA_IL_Chicago-OHare.Intl.AP.725300_TMY3.epw.gz",
    "dulles": "USA_VA_Sterling-Washington.Dulles.Intl.AP.724030_TMY3.epw.gz",
}
"""Weather files shipped with the package (TMY3, see ``envs/building/data/WEATHER_SOURCES.md``)."""

_WEEKDAYS = ("monday", "tuesday", "wednesday", "thursday", "friday", "saturday", "sunday")
_FIELDS = {
    "dry_bulb": 6,
    "dew_point": 7,
    "rel_humidity": 8,
    "pressure": 9,
    "ghi": 13,
    "dni": 14,
    "dhi": 15,
    "wind_dir": 20,
    "wind_speed": 21,
}


@dataclass(frozen=True)
class EPWData:
    """Hourly data of one EPW file; every array has shape ``(n_hours,)``.

    :param location: station name from the ``LOCATION`` line
    :param latitude: degrees north
    :param longitude: degrees east (negative west)
    :param time_zone: hours from UTC (standard time)
    :param elevation: metres
    :param start_weekday: weekday of the first data row, 0 = Monday ... 6 = Sunday
    :param month: month (1-12) of each row
    :param day: day of month of each row
    :param hour: EPW hour 1-24 of each row (the hour *ending* at this time)
    :param dry_bulb: outdoor dry-bulb temperature [C]
    :param dew_point: dew-point temperature [C]
    :param rel_humidity: relative humidity [%]
    :param pressure: station pressure [Pa]
    :param ghi: global horizontal radiation [Wh/m2], i.e. mean W/m2 over the hour
    :param dni: direct normal radiation [Wh/m2]
    :param dhi: diffuse horizontal radiation [Wh/m2]
    :param wind_dir: wind direction [deg from north]
    :param wind_speed: wind speed [m/s]
    """

    location: str
    latitude: float
    longitude: float
    time_zone: float
    elevation: float
    start_weekday: int
    month: np.ndarray
    day: np.ndarray
    hour: np.ndarray
    dry_bulb: np.ndarray
    dew_point: np.ndarray
    rel_humidity: np.ndarray
    pressure: np.ndarray
    ghi: np.ndarray
    dni: np.ndarray
    dhi: np.ndarray
    wind_dir: np.ndarray
    wind_speed: np.ndarray

    @property
    def n_hours(self) -> int:
        """Number of hourly rows."""
        return int(self.dry_bulb.shape[0])


def _open_text(path: str) -> list[str]:
    if path.endswith(".gz"):
        with gzip.open(path, "rt", encoding="latin-1") as f:
            return f.read().splitlines()
    with open(path, encoding="latin-1") as f:
        return f.read().splitlines()


def read_epw(path: str | os.PathLike) -> EPWData:
    """Read an EnergyPlus weather file (plain or gzip-compressed).

    :param path: path of a ``.epw`` or ``.epw.gz`` file
    :return: the hourly data and the station's location
    :raises ValueError: when the file is not a valid EPW file
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"Weather file {path!r} does not exist. Pass 'chicago', 'dulles' or the path of an EPW file.")
    lines = _open_text(path)
    if len(lines) < 9 or not lines[0].startswith("LOCATION"):
        raise ValueError(f"{path!r} is not an EPW file: its first line must start with 'LOCATION' and it needs "
                         "8 header lines followed by hourly data rows.")
    loc = lines[0].split(",")
    try:
        latitude, longitude, time_zone, elevation = (float(loc[i]) for i in (6, 7, 8, 9))
    except (IndexError, ValueError) as err:
        raise ValueError(f"Bad LOCATION line in {path!r}: {lines[0]!r}; expected 10 fields ending with "
                         "latitude, longitude, time zone, elevation.") from err
    start_weekday = 6  # EnergyPlus default (Sunday) when the DATA PERIODS line is missing
    for line in lines[:8]:
        if line.startswith("DATA PERIODS"):
            parts = [p.strip().lower() for p in line.split(",")]
            if len(parts) > 4 and parts[4] in _WEEKDAYS:
                start_weekday = _WEEKDAYS.index(parts[4])
    rows = [r for r in lines[8:] if r.strip()]
    try:
        table = np.array([r.split(",")[:22] for r in rows])
        if table.ndim != 2 or table.shape[1] < 22:
            raise ValueError("short rows")
        month = table[:, 1].astype(np.int64)
        day = table[:, 2].astype(np.int64)
        hour = table[:, 3].astype(np.int64)
        fields = {name: table[:, col].astype(np.float64) for name, col in _FIELDS.items()}
    except ValueError as err:
        raise ValueError(f"Could not parse the data rows of {path!r}: every row needs at least 22 numeric "
                         "comma-separated fields (EPW format).") from err
    return EPWData(location=loc[1], latitude=latitude, longitude=longitude, time_zone=time_zone,
                   elevation=elevation, start_weekday=start_weekday, month=month, day=day, hour=hour, **fields)


def resolve_weather(weather: str | os.PathLike) -> str:
    """Path of a weather file from a shipped name (``"chicago"``, ``"dulles"``) or a path.

    :param weather: name of a shipped file or a path of an EPW file
    :return: the file's path
    """
    name = os.fspath(weather)
    if name.lower() in WEATHER_FILES:
        return str(resources.files("sb3_cdcem.envs.building").joinpath("data", WEATHER_FILES[name.lower()]))
    if not os.path.isfile(name):
        raise ValueError(f"Unknown weather {name!r}: use one of {sorted(WEATHER_FILES)} or the path of an EPW file.")
    return name


HOURS_PER_YEAR = 8760
"""Rows of a full (non-leap) EPW year; a file this long is cyclic (the day after 31 December is 1 January)."""


def check_weather_span(weather: EPWData, path: str, first_day: int, end_day: int, request: str) -> None:
    """Check that a weather file covers the simulated days ``[first_day, end_day)`` (0 = 1 January).

    The building model counts time from the first row of the file as 1 January 00:00, and wraps around the end
    of the file. That is right for a full year (TMY files are cyclic), but a shorter file would silently run
    other days than asked, so for it the days must lie inside the file, which must start on 1 January.

    :param weather: the file's data
    :param path: the file's path (for the message)
    :param first_day: first simulated day, warm-up included (may be negative: days before 1 January)
    :param end_day: one past the last simulated day
    :param request: what asked for these days (for the message), e.g. ``"start=(7, 1), episode_days=7"``
    :raises ValueError: naming the file, its length and the requested days when the file does not cover them
    """
    if weather.n_hours >= HOURS_PER_YEAR:
        return
    n_days = weather.n_hours // 24
    if weather.n_hours == 0 or (int(weather.month[0]), int(weather.day[0])) != (1, 1):
        first = "no rows" if weather.n_hours == 0 else f"its first row is {int(weather.month[0])}/{int(weather.day[0])}"
        raise ValueError(
            f"Weather file {path!r} has {weather.n_hours} hourly rows ({n_days} days) and {first}: a file shorter "
            f"than a year ({HOURS_PER_YEAR} rows) must start on 1 January, as the building model counts days from "
            f"its first row. Requested: {request}. Use a full-year EPW file."
        )
    if first_day < 0 or end_day > n_days:
        raise ValueError(
            f"Weather file {path!r} has {weather.n_hours} hourly rows ({n_days} days from 1 January), but {request} "
            f"simulates days {first_day} to {end_day - 1} of the year (0 = 1 January, warm-up included): the "
            f"model would silently use other days. Use a full-year EPW file, or a start (and episode_days, "
            f"warmup_days) inside its {n_days} days."
        )


def interpolate_hourly(values: np.ndarray, steps_per_hour: int, offset_hours: float) -> np.ndarray:
    """Linear interpolation of a cyclic hourly series onto a finer, regular time grid.

    Row ``k`` of the EPW data is placed at ``k + 1 - offset_hours`` hours after the start of the year
    (``offset_hours=0`` for instantaneous values at the end of the hour such as temperatures,
    ``0.5`` for radiation averaged over the hour). The series wraps around the end of the year.

    :param values: hourly values, shape ``(n_hours,)``
    :param steps_per_hour: number of output points per hour
    :param offset_hours: how many hours before the row's clock time its value belongs
    :return: values at times ``(j + 0.5) / steps_per_hour`` hours (mid-points of the steps), shape
        ``(n_hours * steps_per_hour,)``
    """
    n = values.shape[0]
    t = (np.arange(n * steps_per_hour) + 0.5) / steps_per_hour  # hours since the start of the year
    t_rows = np.arange(n) + 1.0 - offset_hours
    t_ext = np.concatenate([t_rows[-1:] - n, t_rows, t_rows[:1] + n])
    v_ext = np.concatenate([values[-1:], values, values[:1]])
    return np.interp(t, t_ext, v_ext)


def solar_position(day_of_year: np.ndarray, clock_hour: np.ndarray, latitude: float, longitude: float,
                   time_zone: float) -> tuple[np.ndarray, np.ndarray]:
    """Solar zenith and azimuth angles (Spencer's declination and equation of time).

    :param day_of_year: day of the year, 1 = 1 January, shape ``(T,)``
    :param clock_hour: local standard time in hours (0-24), shape ``(T,)``
    :param latitude: degrees north
    :param longitude: degrees east
    :param time_zone: hours from UTC
    :return: ``(zenith, azimuth)`` in radians, azimuth clockwise from north; shapes ``(T,)``
    """
    gamma = 2.0 * np.pi * (day_of_year - 1 + (clock_hour - 12.0) / 24.0) / 365.0
    decl = (0.006918 - 0.399912 * np.cos(gamma) + 0.070257 * np.sin(gamma) - 0.006758 * np.cos(2 * gamma)
            + 0.000907 * np.sin(2 * gamma) - 0.002697 * np.cos(3 * gamma) + 0.00148 * np.sin(3 * gamma))
    eot_min = 229.18 * (0.000075 + 0.001868 * np.cos(gamma) - 0.032077 * np.sin(gamma)
                        - 0.014615 * np.cos(2 * gamma) - 0.040849 * np.sin(2 * gamma))
    solar_time = clock_hour + (eot_min + 4.0 * (longitude - 15.0 * time_zone)) / 60.0
    hour_angle = np.deg2rad(15.0 * (solar_time - 12.0))
    lat = np.deg2rad(latitude)
    cos_zen = np.sin(lat) * np.sin(decl) + np.cos(lat) * np.cos(decl) * np.cos(hour_angle)
    zenith = np.arccos(np.clip(cos_zen, -1.0, 1.0))
    sin_zen = np.maximum(np.sin(zenith), 1e-9)
    cos_az = (np.sin(decl) - np.sin(lat) * cos_zen) / (np.cos(lat) * sin_zen)
    az = np.arccos(np.clip(cos_az, -1.0, 1.0))
    azimuth = np.where(hour_angle > 0.0, 2.0 * np.pi - az, az)  # afternoon: sun west of south
    return zenith, azimuth


def facade_irradiance(dni: np.ndarray, dhi: np.ndarray, ghi: np.ndarray, zenith: np.ndarray,
                      azimuth: np.ndarray, facade_azimuths_deg: np.ndarray,
                      ground_albedo: float = 0.2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Irradiance on vertical facades: beam from the sun's position, isotropic sky and ground diffuse.

    :param dni: direct normal irradiance [W/m2], shape ``(T,)``
    :param dhi: diffuse horizontal irradiance [W/m2], shape ``(T,)``
    :param ghi: global horizontal irradiance [W/m2], shape ``(T,)``
    :param zenith: solar zenith [rad], shape ``(T,)``
    :param azimuth: solar azimuth clockwise from north [rad], shape ``(T,)``
    :param facade_azimuths_deg: outward normal of each facade, clockwise from north [deg], shape ``(F,)``
    :param ground_albedo: ground reflectance
    :return: ``(beam, diffuse, cos_incidence)``: beam and diffuse irradiance on each facade [W/m2] and the
        cosine of the beam's angle of incidence (0 when the sun is behind the facade or down), shapes ``T x F``
    """
    sun_up = (zenith < np.pi / 2)[:, None]
    cos_inc = np.sin(zenith)[:, None] * np.cos(azimuth[:, None] - np.deg2rad(facade_azimuths_deg)[None, :])
    beam = np.where(sun_up, dni[:, None] * np.maximum(cos_inc, 0.0), 0.0)
    diffuse = np.broadcast_to(0.5 * dhi[:, None] + 0.5 * ground_albedo * ghi[:, None], beam.shape).copy()
    return beam, diffuse, np.maximum(cos_inc, 0.0) * sun_up


def wet_bulb(dry_bulb: np.ndarray, rel_humidity: np.ndarray) -> np.ndarray:
    """Wet-bulb temperature from dry bulb [C] and relative humidity [%] (Stull 2011, sea-level fit).

    :param dry_bulb: shape ``(T,)``
    :param rel_humidity: shape ``(T,)``
    :return: wet-bulb temperature [C], shape ``(T,)``
    """
    rh = np.clip(rel_humidity, 5.0, 99.0)
    t = dry_bulb
    return (t * np.arctan(0.151977 * np.sqrt(rh + 8.313659)) + np.arctan(t + rh) - np.arctan(rh - 1.676331)
            + 0.00391838 * rh ** 1.5 * np.arctan(0.023101 * rh) - 4.686035)


def humidity_ratio(dew_point: np.ndarray, pressure: np.ndarray) -> np.ndarray:
    """Humidity ratio [kg water / kg dry air] from the dew point [C] and pressure [Pa] (Magnus formula).

    :param dew_point: shape ``(T,)``
    :param pressure: shape ``(T,)``
    :return: shape ``(T,)``
    """
    pw = 610.94 * np.exp(17.625 * dew_point / (dew_point + 243.04))
    return 0.621945 * pw / (pressure - pw)


def moist_air_enthalpy(dry_bulb: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Specific enthalpy of moist air [J/kg dry air].

    :param dry_bulb: temperature [C], any shape
    :param w: humidity ratio [kg/kg], same shape
    :return: same shape
    """
    return 1006.0 * dry_bulb + w * (2.501e6 + 1860.0 * dry_bulb)
