"""Learned models of the MPC agents (pure torch, no SB3 import).

* :mod:`~sb3_cdcem.common.models.ensemble`: :class:`ProbabilisticEnsemble`, the PETS dynamics ensemble;
* :mod:`~sb3_cdcem.common.models.structure`: :class:`ModelStructure` (the known part of a transition) and
  :class:`StructuredDynamics` (an ensemble that learns only the rest);
* :mod:`~sb3_cdcem.common.models.cost_reward`: :class:`CostModel` and :class:`RewardModel`;
* :mod:`~sb3_cdcem.common.models.training`: the one mini-batch loop that fits all of them.
"""

from sb3_cdcem.common.models.cost_reward import CostModel, RewardModel
from sb3_cdcem.common.models.ensemble import Normalizer, ProbabilisticEnsemble
from sb3_cdcem.common.models.structure import ModelStructure, StructuredDynamics

__all__ = ["CostModel", "ModelStructure", "Normalizer", "ProbabilisticEnsemble", "RewardModel", "StructuredDynamics"]
