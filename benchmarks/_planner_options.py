"""The planner options that select MPC-CDCEM's feasibility rule, and the class defaults a run records.

``benchmarks/reproduce_point_goal.py`` and ``benchmarks/reproduce_building.py`` run "MPC-CDCEM" with these
options at the class defaults and write them into each run's settings, so a stored run is not reused after the
defaults change.
"""

from __future__ import annotations

import inspect
from typing import Any

PLANNER_OPTIONS = ("feasibility_opinion", "feasibility_margin", "cost_aggregation", "cost_quantile", "cost_std_weight")


def class_planner_options(cls: type) -> dict[str, Any]:
    """The defaults of :data:`PLANNER_OPTIONS` in ``cls``'s constructor.

    :param cls: the algorithm class (``MPCCDCEM``)
    :return: ``{option: default}``
    """
    params = inspect.signature(cls.__init__).parameters
    return {name: params[name].default for name in PLANNER_OPTIONS}
