"""One planner core: the (constrained, differentiable) cross-entropy method.

A pure function of an objective. Every MPC algorithm of sb3-cdcem calls :func:`cem_optimize`:

* ``MPCCDCEM`` -- soft LML elites for reward and for feasibility, pooled by ``alpha``
  (``constraint_mode="soft"``, ``kappa > 0``), the constrained differentiable CEM of the paper;
* ``MPCCEM`` -- plain CEM: hard top-k on reward, no constraint (``constraint_mode="none"``, ``kappa=None``);
* the hard constrained rule of CCE / RCE (``constraint_mode="hard"``): the top-k feasible samples by
  reward when at least k are feasible, else the k samples of lowest constraint value.

Shapes: ``B`` batch rows (one Gaussian each), ``N`` samples per row, ``D`` decision dimensions,
``M`` iterations, ``k`` elites.

Conventions (documented in ``docs/algorithms/mpc_cdcem.md``):

* The objective is *maximised* by default (planned return); pass ``maximize=False`` to minimise.
* ``alpha`` is the weight of the **reward** opinion in the linear opinion pool
  ``I = alpha * I_reward + (1 - alpha) * I_feasibility`` (the paper's text, Eq. 3): ``alpha = 1``
  ignores the constraint, ``alpha = 0`` ignores the reward.
* Feasibility uses the violation ``max(0, c - cost_threshold)``; a sample is feasible when its
  violation is 0. Values and violations are z-scored across the N samples of a row before dividing
  by ``kappa`` (``normalize=True``), so the temperature does not depend on the objective's scale.
* A row whose violations are all equal (every sample feasible, or every sample equally infeasible)
  carries no information about feasibility: there the feasibility opinion *abstains*
  and is dropped from the pool, the remaining weight renormalised: the pooled weights equal the reward
  weights instead of being diluted by uniform weights. With ``alpha = 0`` no opinion with weight is
  left, and such a row gets uniform weights (soft) -- the reward is never used. A row whose values
  are all equal gets uniform soft weights ``k / N``.

The feasibility opinion (``feasibility_opinion``, ``constraint_mode="soft"`` only):

* ``"paper"`` (Eq. 3): ``I_feasibility = LML(-c / kappa, k)`` with ``c = z(violation)``. When some samples are
  infeasible it spreads its k units of weight over the feasible samples whatever their return (all feasible
  samples have the same violation, 0), so it pulls the refit toward the *average* feasible plan.
* ``"ranked"``: a soft counterpart of the CCE rule. With ``v = z(values)`` (over all N samples of the row),
  ``c = z(violation)``, ``F`` the feasible samples and ``m = feasibility_margin >= 0``, the score is

  ::

      s_i = v_i                                          for i in F (feasible),
      s_i = min_{j in F} v_j - m - (c_i - min_j c_j)     for i not in F,

  (``min_{j in F} v_j`` is taken as 0 when no sample is feasible; LML is shift-invariant) and
  ``I_feasibility = LML(s / kappa, k)``. Every infeasible score is at least ``m`` below every feasible one
  (``c_i - min_j c_j = violation_i / std(violation) > 0`` for an infeasible sample when some are feasible).
  So: when every sample is feasible, ``s = v`` and the opinion *is* the reward opinion (it abstains, as
  above, which gives the same pool); when at least k are feasible it prefers high-return feasible samples;
  when fewer than k are feasible they all get weight near 1 (exactly 1 as ``kappa -> 0``) and the rest of
  the weight goes to the least-violating samples; with ``kappa = None`` it is exactly the CCE selection of
  ``constraint_mode="hard"``. Without ``normalize`` the same formula uses the raw values and violations.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import torch as th

from sb3_cdcem.common.planning.lml import lml
from sb3_cdcem.common.type_aliases import (
    CONSTRAINT_MODES,
    FEASIBILITY_OPINIONS,
    ConstraintMode,
    FeasibilityOpinion,
)
from sb3_cdcem.common.validation import check_bool, check_choice, check_float, check_int

Objective = Callable[[th.Tensor], "th.Tensor | tuple[th.Tensor, th.Tensor | None]"]
"""Maps samples ``B x N x D`` to values ``B x N``, or to ``(values B x N, constraints B x N)``."""



@dataclass
class CEMConfig:
    """Settings of :func:`cem_optimize`.

    :param n_samples: samples per iteration and batch row (N)
    :param n_elites: elites per iteration (k), ``1 <= k <= N``
    :param n_iterations: CEM iterations (M)
    :param kappa: LML temperature; ``None`` or ``0`` selects the hard top-k indicator (plain CEM)
    :param alpha: weight of the reward opinion in the pool, in ``[0, 1]``; only used by
        ``constraint_mode="soft"``
    :param constraint_mode: ``"none"`` (ignore constraints), ``"soft"`` (CDCEM opinion pool) or
        ``"hard"`` (CCE / RCE elite rule)
    :param cost_threshold: a sample is feasible when its constraint value is ``<= cost_threshold``
    :param feasibility_opinion: ``"paper"`` (Eq. 3: soft top-k of the negated violation) or ``"ranked"``
        (soft CCE: feasible samples by return, above infeasible ones by violation); see the module docstring
    :param feasibility_margin: gap ``m >= 0`` (in z-score units with ``normalize``) between the lowest feasible
        and the highest infeasible score of the ``"ranked"`` opinion
    :param normalize: z-score values and violations across samples before the temperature
    :param momentum: ``mean <- momentum * mean_old + (1 - momentum) * mean_new`` (same for std)
    :param min_std: lower bound on the std after each refit (0 lets it collapse)
    """

    n_samples: int = 100
    n_elites: int = 10
    n_iterations: int = 5
    kappa: float | None = 1.0
    alpha: float = 0.3
    constraint_mode: ConstraintMode = "soft"
    cost_threshold: float = 0.1
    feasibility_opinion: FeasibilityOpinion = "ranked"
    feasibility_margin: float = 1.0
    normalize: bool = True
    momentum: float = 0.1
    min_std: float = 0.0

    def __post_init__(self) -> None:
        self.validate()

    @property
    def hard(self) -> bool:
        """Whether elites are chosen by the hard top-k indicator."""
        return self.kappa is None or self.kappa == 0

    def validate(self) -> None:
        """Raise a ``ValueError`` naming the setting that is wrong and how to fix it."""
        check_int("n_samples", self.n_samples, minimum=1)
        check_int("n_elites", self.n_elites, minimum=1, fix="A common choice is n_elites = n_samples // 10.")
        if self.n_elites > self.n_samples:
            raise ValueError(
                f"n_elites ({self.n_elites}) must not exceed n_samples ({self.n_samples}): "
                "lower n_elites or raise n_samples (a common choice is n_elites = n_samples // 10)."
            )
        check_int("n_iterations", self.n_iterations, minimum=1)
        if self.kappa is not None:
            check_float("kappa", self.kappa, minimum=0.0,
                        fix="Use kappa > 0 for soft elites, or None / 0 for the hard top-k indicator.")
        check_float("alpha", self.alpha, fix="alpha is the weight of the reward opinion, in [0, 1].")
        check_float("cost_threshold", self.cost_threshold,
                    fix="A plan is feasible when its planned cost is at most cost_threshold (default 0.1).")
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(
                f"alpha must lie in [0, 1] (the weight of the reward opinion; 1 ignores the constraint, "
                f"0 ignores the reward), got {self.alpha}."
            )
        if self.constraint_mode not in CONSTRAINT_MODES:
            raise ValueError(f"constraint_mode must be one of {CONSTRAINT_MODES}, got {self.constraint_mode!r}.")
        check_choice(
            "feasibility_opinion", self.feasibility_opinion, FEASIBILITY_OPINIONS,
            fix="'paper' is the paper's Eq. 3, 'ranked' the soft CCE ranking (see sb3_cdcem.common.planning.cem).",
        )
        check_float("feasibility_margin", self.feasibility_margin, minimum=0.0,
                    fix="Use a gap >= 0 between feasible and infeasible scores (default 1.0).")
        check_float("momentum", self.momentum, minimum=0.0, maximum=1.0, max_inclusive=False)
        check_float("min_std", self.min_std, minimum=0.0)
        check_bool("normalize", self.normalize)


class CEMInfo(NamedTuple):
    """Diagnostics of one call of :func:`cem_optimize` (tensors, no host sync).

    :param std: final std, ``B x D``
    :param feasible_fraction: fraction of feasible samples per iteration, ``B x M`` (None without constraints)
    :param mean_value: mean objective value of the samples per iteration, ``B x M``
    :param elite_value: weighted mean objective value of the elites per iteration, ``B x M``
    :param reward_elite_value: weighted mean objective value of the reward opinion's elites alone per
        iteration, ``B x M`` (equals ``elite_value`` without a constraint); ``(elite_value - mean_value) /
        (reward_elite_value - mean_value)`` is how much of the reward opinion's pull on the planned return
        the pooled refit keeps
    :param reward_overlap: overlap ``sum_i min(I_i, I_reward_i) / k`` of the pooled weights with the reward
        opinion's, in ``[0, 1]``, per iteration, ``B x M`` (1 when the feasibility opinion abstains)
    :param feasibility_active: 1 where the feasibility opinion spoke (its row's violations were not all
        equal), else 0, per iteration, ``B x M`` (None without constraints)
    """

    std: th.Tensor
    feasible_fraction: th.Tensor | None
    mean_value: th.Tensor
    elite_value: th.Tensor
    reward_elite_value: th.Tensor | None = None
    reward_overlap: th.Tensor | None = None
    feasibility_active: th.Tensor | None = None


class Opinions(NamedTuple):
    """The opinions that :func:`elite_weights` pooled (for diagnostics), each row of a weight summing to k.

    :param reward: the reward opinion ``I_reward``, ``B x N``
    :param feasibility: the feasibility opinion ``I_feasibility`` before abstention, ``B x N``; for
        ``constraint_mode="hard"`` the CCE selection; None without constraints or with ``alpha = 1``
    :param active: whether the feasibility opinion spoke in each row, ``B`` (bool; None without constraints):
        False where the row's violations were all equal, and the pool then uses the reward opinion alone
    """

    reward: th.Tensor
    feasibility: th.Tensor | None
    active: th.Tensor | None


@dataclass
class _Trace:
    feasible: list[th.Tensor] = field(default_factory=list)
    mean_value: list[th.Tensor] = field(default_factory=list)
    elite_value: list[th.Tensor] = field(default_factory=list)
    reward_elite_value: list[th.Tensor] = field(default_factory=list)
    reward_overlap: list[th.Tensor] = field(default_factory=list)
    active: list[th.Tensor] = field(default_factory=list)


def _zscore(x: th.Tensor, eps: float = 1e-8) -> tuple[th.Tensor, th.Tensor]:
    """Z-score over the last dim; also return a mask of rows whose entries are all equal (``B x 1``)."""
    mean = x.mean(dim=-1, keepdim=True)
    centred = x - mean
    std = centred.pow(2).mean(dim=-1, keepdim=True).sqrt()
    scale = x.abs().amax(dim=-1, keepdim=True).clamp_min(1.0)
    constant = std <= eps * scale
    return centred / th.where(constant, th.ones_like(std), std), constant


def _as_bound(bound: th.Tensor | float | None, like: th.Tensor) -> th.Tensor | None:
    """A bound as a tensor broadcastable to ``B x 1 x D`` (samples), on ``like``'s device and dtype."""
    if bound is None:
        return None
    b = th.as_tensor(bound, device=like.device, dtype=like.dtype)
    return b.unsqueeze(-2) if b.dim() == 2 else b


def _select(score: th.Tensor, k: int, kappa: float | None) -> th.Tensor:
    """Elite weights ``B x N`` summing to k per row: hard top-k indicator or soft LML elites."""
    if kappa is None or kappa == 0:
        idx = score.topk(k, dim=-1).indices
        return th.zeros_like(score).scatter_(-1, idx, 1.0)
    return lml(score / kappa, k)


def ranked_scores(v: th.Tensor, c: th.Tensor, feasible: th.Tensor, margin: float) -> th.Tensor:
    """Scores of the ``"ranked"`` feasibility opinion: feasible samples by value, above infeasible ones by violation.

    ``s_i = v_i`` for a feasible sample; ``s_i = min_{j in F} v_j - margin - (c_i - min_j c_j)`` for an
    infeasible one (``min_{j in F} v_j = 0`` in a row without feasible samples).

    :param v: (z-scored) values ``B x N``, larger is better
    :param c: (z-scored) violations ``B x N``, an increasing function of the violation
    :param feasible: feasibility mask ``B x N`` (bool)
    :param margin: gap ``>= 0`` between the lowest feasible and the highest infeasible score
    :return: scores ``B x N``
    """
    lowest = th.where(feasible, v, th.full_like(v, float("inf"))).amin(dim=-1, keepdim=True)
    lowest = th.where(feasible.any(dim=-1, keepdim=True), lowest, th.zeros_like(lowest))
    return th.where(feasible, v, lowest - margin - (c - c.amin(dim=-1, keepdim=True)))


def _violation(constraints: th.Tensor, config: CEMConfig) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """Violations ``max(0, c - threshold)`` ``B x N``, their (z-scored) values ``B x N``, constant rows ``B x 1``."""
    violation = (constraints - config.cost_threshold).clamp_min(0.0)
    c, constant = _zscore(violation)
    return violation, (c if config.normalize else violation), constant


def _hard_rule(
    v: th.Tensor, constraints: th.Tensor, config: CEMConfig, return_opinions: bool
) -> th.Tensor | tuple[th.Tensor, Opinions]:
    """CCE / RCE: top-k feasible by reward if at least k are feasible, else the k lowest violations."""
    k = config.n_elites
    violation, c, constant = _violation(constraints, config)
    feasible = violation <= 0
    enough = feasible.sum(dim=-1, keepdim=True) >= k
    v_rank = v - v.amin(dim=-1, keepdim=True)  # >= 0, so infeasible ones (-1) rank below every feasible one
    by_reward = th.where(feasible, v_rank, -th.ones_like(v_rank))
    weights = _select(th.where(enough, by_reward, -c), k, config.kappa)
    if not return_opinions:
        return weights
    return weights, Opinions(_select(v, k, config.kappa), weights, ~constant.squeeze(-1))


def elite_weights(
    values: th.Tensor,
    constraints: th.Tensor | None,
    config: CEMConfig,
    return_opinions: bool = False,
) -> th.Tensor | tuple[th.Tensor, Opinions]:
    """Elite weights for one CEM iteration (larger values are better).

    :param values: objective values ``B x N`` (to maximise)
    :param constraints: constraint values ``B x N`` (feasible when ``<= config.cost_threshold``), or None
    :param config: planner settings
    :param return_opinions: also return the pooled :class:`Opinions` (for diagnostics)
    :return: weights ``B x N``, each row summing to ``config.n_elites`` (and the :class:`Opinions` when
        ``return_opinions``)
    """
    k = config.n_elites
    v = _zscore(values)[0] if config.normalize else values
    if config.constraint_mode == "hard" and constraints is not None:
        return _hard_rule(v, constraints, config, return_opinions)
    i_reward = _select(v, k, config.kappa)
    if constraints is None or config.constraint_mode == "none":
        return (i_reward, Opinions(i_reward, None, None)) if return_opinions else i_reward
    violation, c, constant = _violation(constraints, config)
    active = ~constant.squeeze(-1)
    feasible = violation <= 0
    # CDCEM: linear opinion pool of the reward and the feasibility opinions.
    if config.alpha == 1.0:
        return (i_reward, Opinions(i_reward, None, active)) if return_opinions else i_reward
    if config.feasibility_opinion == "ranked":
        i_feasible = _select(ranked_scores(v, c, feasible, config.feasibility_margin), k, config.kappa)
    else:
        i_feasible = _select(-c, k, config.kappa)
    opinion = i_feasible
    if config.alpha > 0:
        # A constant feasibility opinion abstains: drop it from the pool and renormalise the rest.
        i_feasible = th.where(constant, i_reward, i_feasible)
    weights = config.alpha * i_reward + (1.0 - config.alpha) * i_feasible
    return (weights, Opinions(i_reward, opinion, active)) if return_opinions else weights


def cem_optimize(
    objective: Objective,
    mean: th.Tensor,
    std: th.Tensor,
    config: CEMConfig,
    lower: th.Tensor | float | None = None,
    upper: th.Tensor | float | None = None,
    maximize: bool = True,
    generator: th.Generator | None = None,
    return_info: bool = False,
) -> th.Tensor | tuple[th.Tensor, CEMInfo]:
    """Optimise ``objective`` over a batch of diagonal Gaussians with the (constrained, differentiable) CEM.

    Per iteration: sample ``X = mean + std * eps`` (reparameterised, clamped into the bounds), evaluate the
    objective, weight the samples with :func:`elite_weights`, and refit ``mean = sum_i I_i X_i / k`` and
    ``std^2 = sum_i I_i (X_i - mean)^2 / k``. With soft elites (``kappa > 0``) the returned mean is a
    differentiable function of the initial mean and std and of every parameter the objective uses.

    :param objective: maps samples ``B x N x D`` to values ``B x N`` or to ``(values, constraints)``,
        each ``B x N``; the constraint values are used by ``constraint_mode`` "soft" and "hard"
    :param mean: initial means ``B x D``
    :param std: initial stds ``B x D`` (or broadcastable), non-negative
    :param config: planner settings
    :param lower: lower bound of the decision variables (broadcastable to ``B x D``), or None
    :param upper: upper bound of the decision variables (broadcastable to ``B x D``), or None
    :param maximize: maximise the objective values (True) or minimise them (False)
    :param generator: torch generator on ``mean``'s device for reproducible noise
    :param return_info: also return a :class:`CEMInfo` with the final std and diagnostics
    :return: the final mean ``B x D`` (and the :class:`CEMInfo` when ``return_info``)
    """
    if mean.dim() != 2:
        raise ValueError(f"mean must have shape B x D, got {tuple(mean.shape)}.")
    std = th.broadcast_to(std, mean.shape)
    if not bool(th.isfinite(mean).all()) or not bool(th.isfinite(std).all()):
        raise ValueError("The initial mean and std of the planner must be finite (check the observation and model).")
    if bool((std < 0).any()):
        raise ValueError("The initial std of the planner must be non-negative.")
    needs_constraint = config.constraint_mode != "none"
    batch, dim = mean.shape
    n, k = config.n_samples, config.n_elites
    lo = _as_bound(lower, mean)
    hi = _as_bound(upper, mean)
    trace = _Trace()
    for _ in range(config.n_iterations):
        eps = th.randn(batch, n, dim, generator=generator, device=mean.device, dtype=mean.dtype)
        samples = mean.unsqueeze(1) + std.unsqueeze(1) * eps
        if lo is not None or hi is not None:
            samples = th.clamp(samples, min=lo, max=hi)
        out = objective(samples)
        values, constraints = out if isinstance(out, tuple) else (out, None)
        if values.shape != (batch, n):
            raise ValueError(
                f"The objective must return values of shape B x N = {(batch, n)}, got {tuple(values.shape)}."
            )
        if needs_constraint and constraints is None:
            raise ValueError(
                f"constraint_mode={config.constraint_mode!r} needs constraint values: make the objective return "
                "(values, constraints), or use constraint_mode='none'."
            )
        signed = values if maximize else -values
        selected = elite_weights(signed, constraints if needs_constraint else None, config, return_opinions=return_info)
        weights, opinions = selected if isinstance(selected, tuple) else (selected, None)
        new_mean = th.einsum("bn,bnd->bd", weights, samples) / k
        new_var = th.einsum("bn,bnd->bd", weights, (samples - new_mean.unsqueeze(1)).pow(2)) / k
        new_std = new_var.clamp_min(1e-12).sqrt()
        if config.min_std > 0:
            new_std = new_std.clamp_min(config.min_std)
        if config.momentum > 0:
            new_mean = config.momentum * mean + (1.0 - config.momentum) * new_mean
            new_std = config.momentum * std + (1.0 - config.momentum) * new_std
        mean, std = new_mean, new_std
        if opinions is not None:
            detached = values.detach()
            trace.mean_value.append(detached.mean(dim=-1))
            w, w_reward = weights.detach(), opinions.reward.detach()
            trace.elite_value.append((w * detached).sum(dim=-1) / k)
            trace.reward_elite_value.append((w_reward * detached).sum(dim=-1) / k)
            trace.reward_overlap.append(th.minimum(w, w_reward).sum(dim=-1) / k)
            if constraints is not None:
                trace.feasible.append((constraints.detach() <= config.cost_threshold).to(mean.dtype).mean(dim=-1))
            if opinions.active is not None:
                trace.active.append(opinions.active.to(mean.dtype))
    if not return_info:
        return mean
    info = CEMInfo(
        std=std,
        feasible_fraction=th.stack(trace.feasible, dim=-1) if trace.feasible else None,
        mean_value=th.stack(trace.mean_value, dim=-1),
        elite_value=th.stack(trace.elite_value, dim=-1),
        reward_elite_value=th.stack(trace.reward_elite_value, dim=-1),
        reward_overlap=th.stack(trace.reward_overlap, dim=-1),
        feasibility_active=th.stack(trace.active, dim=-1) if trace.active else None,
    )
    return mean, info
