"""Learned models of the MPC agents (pure torch, no SB3 import).

* :mod:`~sb3_cdcem.common.models.ensemble`: :class:`ProbabilisticEnsemble`, the PETS dynamics ensemble;
* :mod:`~sb3_cdcem.common.models.structure`: :class:`ModelStructure` (the known part of a transition) and
  :class:`StructuredDynamics` (an ensemble that learns only the rest);
* :mod:`~sb3_cdcem.common.models.cost_reward`: :class:`CostModel` and :class:`RewardModel`;
* :mod:`~sb3_cdcem.common.models.training`: the one mini-batch loop that fits all of them
  (:func:`holdout_split`, :func:`shuffled_batches` / :func:`member_batches`, :func:`train_minibatches`,
  :class:`BestWeights`).

Shapes in the docstrings: ``N`` rows of data, ``O`` observation, ``A`` action, ``T`` target (``O`` for
state deltas), ``F`` features, ``E`` members, ``K`` chosen members, ``B`` / ``b`` batch, ``M`` particles.
"""

from sb3_cdcem.common.models.cost_reward import CostModel, RewardModel
from sb3_cdcem.common.models.ensemble import Normalizer, ProbabilisticEnsemble
from sb3_cdcem.common.models.structure import ModelStructure, StructuredDynamics
from sb3_cdcem.common.models.training import (
    BestWeights,
    TrainResult,
    holdout_split,
    member_batches,
    shuffled_batches,
    train_minibatches,
)

__all__ = [
    "BestWeights",
    "CostModel",
    "ModelStructure",
    "Normalizer",
    "ProbabilisticEnsemble",
    "RewardModel",
    "StructuredDynamics",
    "TrainResult",
    "holdout_split",
    "member_batches",
    "shuffled_batches",
    "train_minibatches",
]
