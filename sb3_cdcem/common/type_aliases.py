"""Type aliases of sb3-cdcem: the known-function type, the enum-like settings, what an env may offer the planner.

Each ``Literal`` below has a tuple of its values beside it (``get_args``), which the settings checks use, so
the accepted strings are written once.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Literal, Protocol, get_args, runtime_checkable

import torch as th

if TYPE_CHECKING:
    from sb3_cdcem.common.models.structure import ModelStructure

TransitionFn = Callable[[th.Tensor, th.Tensor, th.Tensor], th.Tensor]
"""A known per-step function ``fn(obs ... x O, action ... x A, next_obs ... x O) -> ...`` on torch tensors (same
leading dims): the reward, or the *expected* constraint cost."""

ConstraintMode = Literal["none", "soft", "hard"]
"""How the planner treats the planned cost: ignore it, CDCEM's opinion pool, or the CCE / RCE elite rule."""
CONSTRAINT_MODES: tuple[str, ...] = get_args(ConstraintMode)

FeasibilityOpinion = Literal["paper", "ranked"]
"""CDCEM's feasibility opinion: the paper's soft top-k of the negated violation, or the soft CCE ranking
(feasible samples by return above infeasible ones by violation)."""
FEASIBILITY_OPINIONS: tuple[str, ...] = get_args(FeasibilityOpinion)

Propagation = Literal["ts1", "tsinf", "expectation"]
"""PETS trajectory sampling: a new member per step, one member per particle, or the members' mean."""
PROPAGATIONS: tuple[str, ...] = get_args(Propagation)

CostAggregation = Literal["mean", "max", "quantile", "mean_std"]
"""How a planned trajectory's cost is read off its particles: the mean, the worst case (RCE), an upper quantile
(``cost_quantile``), or the mean plus ``cost_std_weight`` standard deviations (a disagreement margin)."""
COST_AGGREGATIONS: tuple[str, ...] = get_args(CostAggregation)

CostParticles = Literal["sampled", "members"]
"""Which particles a planned trajectory's cost is read off: the planner's sampled particles (those of the return), or
one noise-free particle per ensemble member (the members' mean paths, under ``"tsinf"``)."""
COST_PARTICLES: tuple[str, ...] = get_args(CostParticles)

WarmStart = Literal["shift", "keep", "none"]
"""How the last plan starts the next one: shifted by one step, kept, or not used."""
WARM_STARTS: tuple[str, ...] = get_args(WarmStart)

LagrangeMethod = Literal["gradient", "pid"]
"""How PPO-Lagrangian's multiplier is updated: gradient ascent, or the PID Lagrangian."""
LAGRANGE_METHODS: tuple[str, ...] = get_args(LagrangeMethod)


@runtime_checkable
class PlannerEnv(Protocol):
    """What an environment may offer the MPC planner (each attribute is optional; see ``docs/envs.md``).

    * ``torch_reward(obs, action, next_obs)``: the reward on batched torch tensors (a :data:`TransitionFn`);
    * ``torch_cost(obs, action, next_obs)``: the per-step cost on batched torch tensors;
    * ``model_structure``: the transition's known structure for the dynamics ensemble.
    """

    def torch_reward(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor: ...

    def torch_cost(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor: ...

    @property
    def model_structure(self) -> ModelStructure: ...
