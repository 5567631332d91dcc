"""The building HVAC energy task (reduced-order DOE large office) and its pieces.

* :mod:`~sb3_cdcem.envs.building.env`: :class:`BuildingEnv`, the gymnasium environment;
* :mod:`~sb3_cdcem.envs.building.thermal`: the reduced-order thermal and plant model;
* :mod:`~sb3_cdcem.envs.building.comfort`: PMV / PPD (ISO 7730) and the dynamic clothing model;
* :mod:`~sb3_cdcem.envs.building.weather`: TMY3 weather files;
* :mod:`~sb3_cdcem.envs.building.schedules`: occupancy and set-point schedules;
* :mod:`~sb3_cdcem.envs.building.structure`: :class:`BuildingStructure`, the known part of a transition;
* :mod:`~sb3_cdcem.envs.building.controllers`: the rule-based baselines (NSU, flat, bang-bang).
"""

from sb3_cdcem.envs.building.controllers import BangBangController, FlatSetpointController, NSUController
from sb3_cdcem.envs.building.env import OBS_DIM, OBS_FIELDS, OBS_INDEX, BuildingEnv, day_of_year, with_params
from sb3_cdcem.envs.building.structure import BuildingStructure

__all__ = [
    "OBS_DIM",
    "OBS_FIELDS",
    "OBS_INDEX",
    "BangBangController",
    "BuildingEnv",
    "BuildingStructure",
    "FlatSetpointController",
    "NSUController",
    "day_of_year",
    "with_params",
]
