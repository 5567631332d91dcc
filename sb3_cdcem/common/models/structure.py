"""Known structure of a transition: the ensemble learns what must be learned, geometry does the rest.

PETS (Chua et al. 2018) pre- and post-processes observations for the model (``obs_preproc``,
``targ_proc``, ``obs_postproc``). A :class:`ModelStructure` does the same for this package: the ensemble
predicts ``targets(obs, next_obs)`` (``... x T``) from ``features(obs)`` (``... x F``) and the action, and
``next_obs(obs, targets)`` rebuilds the next observation exactly. An environment offers one as its
``model_structure`` attribute (the MPC algorithms take it, like ``torch_reward``), or a user passes
``model_structure=`` to the algorithm.

Example: a robot that sees its goal in its own frame. The goal's next robot-frame vector is a rotation
and shift of the current one by the robot's own motion, so the ensemble only needs the motion
(``Δx, Δy`` in the robot frame and the yaw change), which depends on the robot's sensors and the action,
not on where the goal is (:class:`sb3_cdcem.envs.point_goal.PointGoalStructure`).
"""

from __future__ import annotations

import numpy as np
import torch as th
from torch import nn

from sb3_cdcem.common.models.ensemble import FoldedWeights, ProbabilisticEnsemble

__all__ = ["ModelStructure", "StructuredDynamics"]


class ModelStructure:
    """What a dynamics model learns of a transition, and how the next observation follows from it.

    Subclasses set ``feature_dim`` and ``target_dim`` and implement the three maps, batched over any
    leading dimensions and differentiable (the planner's gradients flow through them). Instances are pickled
    with a saved model, so keep them plain (sizes and slices, no environment handles).

    :ivar feature_dim: size ``F`` of :meth:`features`
    :ivar target_dim: size ``T`` of :meth:`targets`
    """

    feature_dim: int
    target_dim: int

    def features(self, obs: th.Tensor) -> th.Tensor:
        """:param obs: observations ``... x O``
        :return: the model's inputs (besides the action), ``... x F``
        """
        raise NotImplementedError

    def targets(self, obs: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """:param obs: observations ``... x O``
        :param next_obs: next observations ``... x O``
        :return: what the model predicts, ``... x T``
        """
        raise NotImplementedError

    def next_obs(self, obs: th.Tensor, targets: th.Tensor) -> th.Tensor:
        """The inverse of :meth:`targets`: ``next_obs(obs, targets(obs, o2)) == o2``.

        :param obs: observations ``... x O``
        :param targets: (predicted) targets ``... x T``
        :return: next observations ``... x O``
        """
        raise NotImplementedError


class StructuredDynamics(nn.Module):
    """A :class:`ProbabilisticEnsemble` on a :class:`ModelStructure`'s features and targets.

    It has the interface the rollouts and the MPC algorithms use (``obs_dim``, ``action_dim``,
    ``target_dim``, ``n_elites``, :meth:`fit`, :meth:`step`, :meth:`fold_weights`), with observations of
    the environment's size ``O``; the ensemble itself (``model``, with its elites and validation errors) maps ``F``
    features and the action to ``T`` targets.

    :param structure: the transition's structure
    :param obs_dim: observation size ``O``
    :param action_dim: action size ``A``
    :param ensemble_kwargs: keyword arguments of :class:`ProbabilisticEnsemble` (``ensemble_size``,
        ``n_elites``, ``hidden_sizes``, ...)
    """

    def __init__(self, structure: ModelStructure, obs_dim: int, action_dim: int, **ensemble_kwargs) -> None:
        super().__init__()
        if not isinstance(structure, ModelStructure):
            raise ValueError(
                f"model_structure must be a sb3_cdcem.common.models.ModelStructure, got {type(structure).__name__}."
            )
        self.structure = structure
        self.obs_dim, self.action_dim = int(obs_dim), int(action_dim)
        self.model = ProbabilisticEnsemble(
            structure.feature_dim, action_dim, target_dim=structure.target_dim, **ensemble_kwargs
        )

    @property
    def target_dim(self) -> int:
        """Size ``T`` of the ensemble's targets (the size of the transition noise)."""
        return self.model.target_dim

    @property
    def n_elites(self) -> int:
        """Number of elite members the ensemble predicts with."""
        return self.model.n_elites

    def fold_weights(self) -> FoldedWeights:
        """The ensemble's :meth:`ProbabilisticEnsemble.fold_weights` (shapes over ``F`` features and ``T`` targets)."""
        return self.model.fold_weights()

    def fit(
        self,
        obs: np.ndarray | th.Tensor,
        action: np.ndarray | th.Tensor,
        next_obs: np.ndarray | th.Tensor,
        epochs: int,
        batch_size: int,
        optimizer: th.optim.Optimizer,
        **kwargs,
    ) -> dict[str, float]:
        """Fit the ensemble on ``features(obs)`` (``N x F``), ``action`` -> ``targets(obs, next_obs)`` (``N x T``).

        :param obs: observations ``N x O``
        :param action: actions ``N x A``
        :param next_obs: next observations ``N x O``
        :param epochs: maximum number of passes over the training data
        :param batch_size: mini-batch size (per member)
        :param optimizer: optimizer over this module's parameters
        :param kwargs: the other keywords of :meth:`ProbabilisticEnsemble.fit`
        :return: the statistics of :meth:`ProbabilisticEnsemble.fit`
        """
        dev, dtype = self.model.device, self.model.output.weight.dtype
        obs_t, next_t = (th.as_tensor(v, dtype=dtype, device=dev) for v in (obs, next_obs))
        if obs_t.ndim != 2 or obs_t.shape[1] != self.obs_dim or next_t.shape != obs_t.shape:
            raise ValueError(
                f"fit needs obs and next_obs N x {self.obs_dim}, got {tuple(obs_t.shape)}, {tuple(next_t.shape)}."
            )
        with th.no_grad():
            features, targets = self.structure.features(obs_t), self.structure.targets(obs_t, next_t)
        return self.model.fit(features, action, None, epochs, batch_size, optimizer, targets=targets, **kwargs)

    def step(self, obs: th.Tensor, action: th.Tensor, propagation: str = "ts1", **kwargs) -> th.Tensor:
        """Sample targets with :meth:`ProbabilisticEnsemble.step` and rebuild the next observations.

        :param obs: observations ``M x O``
        :param action: actions ``M x A``
        :param propagation: ``"ts1"``, ``"tsinf"`` or ``"expectation"``
        :param kwargs: the other keywords of :meth:`ProbabilisticEnsemble.step` (``noise`` is ``M x T`` or
            ``P x 1 x T``)
        :return: next observations ``M x O``
        """
        targets = self.model.step(self.structure.features(obs), action, propagation, residual=False, **kwargs)
        return self.structure.next_obs(obs, targets)
