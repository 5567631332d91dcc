"""Hourly schedules of the DOE large office (occupancy, lights, plug loads, set-points, HVAC hours).

Each schedule is a table of 24 hourly values for three day types: weekday (Monday-Friday),
Saturday, and Sunday (holidays are not modelled). Occupancy and the cooling set-point schedule
are those of REFERENCE section 9; lights and plug loads follow the shape of the DOE commercial
reference building schedules (office lighting and equipment), as approximations.
"""

from __future__ import annotations

import numpy as np

WEEKDAY, SATURDAY, SUNDAY = 0, 1, 2


def _table(*segments: tuple[int, int, float]) -> np.ndarray:
    out = np.full(24, np.nan)
    for start, end, value in segments:
        out[start:end] = value
    if np.isnan(out).any():
        raise AssertionError("schedule table has gaps")
    return out


# Rows: weekday, Saturday, Sunday; columns: hour of the day 0..23 (the hour starting at that time).
OCCUPANCY = np.stack([
    _table((0, 6, 0.0), (6, 7, 0.1), (7, 8, 0.2), (8, 12, 0.95), (12, 13, 0.5), (13, 17, 0.95), (17, 18, 0.7),
           (18, 20, 0.4), (20, 22, 0.1), (22, 24, 0.05)),
    _table((0, 6, 0.0), (6, 8, 0.1), (8, 12, 0.3), (12, 17, 0.1), (17, 19, 0.05), (19, 24, 0.0)),
    _table((0, 6, 0.0), (6, 18, 0.05), (18, 24, 0.0)),
])
LIGHTS = np.stack([
    _table((0, 5, 0.05), (5, 7, 0.1), (7, 8, 0.3), (8, 17, 0.9), (17, 18, 0.7), (18, 20, 0.5), (20, 22, 0.3),
           (22, 23, 0.1), (23, 24, 0.05)),
    _table((0, 6, 0.05), (6, 8, 0.1), (8, 12, 0.3), (12, 17, 0.15), (17, 24, 0.05)),
    _table((0, 24, 0.05)),
])
EQUIPMENT = np.stack([
    _table((0, 8, 0.4), (8, 12, 0.9), (12, 13, 0.8), (13, 17, 0.9), (17, 18, 0.8), (18, 20, 0.6), (20, 22, 0.5),
           (22, 24, 0.4)),
    _table((0, 6, 0.3), (6, 8, 0.4), (8, 12, 0.5), (12, 17, 0.35), (17, 24, 0.3)),
    _table((0, 24, 0.3)),
])
COOLING_SETPOINT = np.stack([  # the "NSU" (night set-up) schedule
    _table((0, 6, 26.7), (6, 22, 24.0), (22, 24, 26.7)),
    _table((0, 6, 26.7), (6, 18, 24.0), (18, 24, 26.7)),
    _table((0, 24, 26.7)),
])
HEATING_SETPOINT = np.stack([  # electric baseboards: occupied 21 C, set-back 15.6 C
    _table((0, 6, 15.6), (6, 22, 21.0), (22, 24, 15.6)),
    _table((0, 6, 15.6), (6, 18, 21.0), (18, 24, 15.6)),
    _table((0, 24, 15.6)),
])
HVAC_AVAILABLE = np.stack([  # air handlers run (minimum flow, outdoor air) in these hours; night cycle otherwise
    _table((0, 6, 0.0), (6, 22, 1.0), (22, 24, 0.0)),
    _table((0, 6, 0.0), (6, 18, 1.0), (18, 24, 0.0)),
    _table((0, 24, 0.0)),
])
OCCUPIED_THRESHOLD = 0.5
"""Occupancy fraction from which an hour counts as occupied for the comfort constraint.

0.5 makes the occupied hours the office's core hours (weekdays 08:00-18:00 on the DOE schedule, when
most occupants are in), the hours in which the paper judges comfort. With 0.1 the early-morning and
late-evening hours (10-20 % occupancy) would count too, where the 30 % minimum VAV flow overcools
perimeter zones after cool nights under the default schedule."""


def day_type(weekday: np.ndarray | int) -> np.ndarray:
    """Day type (0 weekday, 1 Saturday, 2 Sunday) from the weekday (0 = Monday ... 6 = Sunday).

    :param weekday: any shape
    :return: same shape, int
    """
    wd = np.asarray(weekday)
    return np.where(wd < 5, WEEKDAY, np.where(wd == 5, SATURDAY, SUNDAY))


def lookup(table: np.ndarray, weekday: np.ndarray | int, hour: np.ndarray | float) -> np.ndarray:
    """Value of an hourly schedule table.

    :param table: shape ``3 x 24`` (day type x hour)
    :param weekday: 0 = Monday ... 6 = Sunday, any shape broadcastable with ``hour``
    :param hour: time of day in hours [0, 24)
    :return: broadcast shape
    """
    h = np.clip(np.floor(np.asarray(hour, dtype=np.float64) + 1e-9).astype(np.int64), 0, 23)
    return table[day_type(weekday), h]


def nsu_setpoint(weekday: np.ndarray | int, hour: np.ndarray | float) -> np.ndarray:
    """Default cooling set-point [C] of the NSU schedule.

    :param weekday: 0 = Monday ... 6 = Sunday
    :param hour: time of day [h]
    :return: broadcast shape
    """
    return lookup(COOLING_SETPOINT, weekday, hour)
