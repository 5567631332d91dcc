"""The planner options that select MPC-CDCEM's feasibility rule, and the class defaults a run records.

``benchmarks/reproduce_point_goal.py`` and ``benchmarks/reproduce_building.py`` run "MPC-CDCEM" with these
options at the class defaults and write them into each run's settings, so a stored run is not reused after the
defaults change.

An option added after runs were stored (:data:`LEGACY_VALUES`) is left out of a run's settings while it has the
value that every earlier run had, so those runs stay reusable: their settings were exactly that.
"""

from __future__ import annotations

import inspect
from typing import Any

PLANNER_OPTIONS = ("feasibility_opinion", "feasibility_margin", "cost_aggregation", "cost_quantile", "cost_std_weight",
                   "transition_noise", "cost_particles")
# option -> the behaviour of every run stored before the option existed
LEGACY_VALUES: dict[str, Any] = {"transition_noise": True, "cost_particles": "sampled"}


def without_legacy(options: dict[str, Any]) -> dict[str, Any]:
    """``options`` without the later options (:data:`LEGACY_VALUES`) that have their earlier value.

    :param options: ``{option: value}``
    :return: a new dict
    """
    return {k: v for k, v in options.items() if not (k in LEGACY_VALUES and v == LEGACY_VALUES[k])}


def class_planner_options(cls: type) -> dict[str, Any]:
    """The defaults of :data:`PLANNER_OPTIONS` in ``cls``'s constructor (a later option at its earlier value left out).

    :param cls: the algorithm class (``MPCCDCEM``)
    :return: ``{option: default}``
    """
    params = inspect.signature(cls.__init__).parameters
    return without_legacy({name: params[name].default for name in PLANNER_OPTIONS})
