"""Differentiable model rollouts: the planning objectives of (constrained) CEM.

Particle layout: for ``B`` start states, ``N`` candidate action sequences each and ``P``
particles per sequence, the ``M = P * B * N`` particles are stacked particle-major: row
``m = p * (B * N) + b * N + n``. With ``"tsinf"`` propagation particle ``p`` keeps elite
``p // (P / n_elites)`` when ``P`` is a multiple of ``n_elites`` (equal contiguous blocks, the
fast path of :meth:`ProbabilisticEnsemble.step`), else elite ``p % n_elites``.

The planned cost of one action sequence is read off its ``P`` particle costs ``C_1..C_P`` (each the sum of the
per-step costs along one particle) by ``cost_aggregation``:

* ``"mean"``: ``mean_p C_p`` (the expected cost under the model);
* ``"max"``: ``max_p C_p`` (the worst particle, RCE's rule);
* ``"quantile"``: the upper ``cost_quantile``-quantile of the particle costs, linearly interpolated between
  order statistics (``torch.quantile``'s default): with ``C_(0) <= ... <= C_(P-1)`` sorted and
  ``r = (P - 1) q``, it is ``C_(floor r) + (r - floor r) (C_(ceil r) - C_(floor r))``; ``q = 1`` is ``"max"``,
  ``q = 0.5`` the median;
* ``"mean_std"``: ``mean_p C_p + cost_std_weight * std_p C_p`` (population std over the particles), a margin
  for the spread of the particles: under ``"tsinf"`` each particle keeps one ensemble member, so the spread
  measures the members' disagreement plus the transition noise.
"""

from __future__ import annotations

import torch as th

from sb3_cdcem.common.models.ensemble import ProbabilisticEnsemble
from sb3_cdcem.common.models.structure import StructuredDynamics
from sb3_cdcem.common.type_aliases import COST_AGGREGATIONS, PROPAGATIONS, TransitionFn
from sb3_cdcem.common.validation import check_float


def check_cost_aggregation(cost_aggregation: str, cost_quantile: float, cost_std_weight: float) -> tuple[float, float]:
    """Raise a ``ValueError`` naming a wrong cost-aggregation setting; return ``(cost_quantile, cost_std_weight)``.

    :param cost_aggregation: one of ``COST_AGGREGATIONS``
    :param cost_quantile: the quantile of ``"quantile"``, in ``(0, 1]``
    :param cost_std_weight: the std weight of ``"mean_std"``, ``>= 0``
    :return: the quantile and the std weight as floats
    """
    if cost_aggregation not in COST_AGGREGATIONS:
        raise ValueError(f"Unknown cost_aggregation {cost_aggregation!r}; use one of {COST_AGGREGATIONS}.")
    q = check_float("cost_quantile", cost_quantile, 0.0, 1.0, min_inclusive=False,
                    fix="Use an upper quantile such as 0.9 (1.0 is the worst particle, as cost_aggregation='max').")
    beta = check_float("cost_std_weight", cost_std_weight, minimum=0.0,
                       fix="Use the number of particle standard deviations added to the mean cost, e.g. 1.0.")
    return q, beta


def aggregate_cost(
    particle_costs: th.Tensor,
    cost_aggregation: str = "mean",
    cost_quantile: float = 0.9,
    cost_std_weight: float = 1.0,
) -> th.Tensor:
    """The planned cost of each action sequence from its particles' costs (see the module docstring).

    :param particle_costs: costs ``P x ...`` (particles first), e.g. ``P x B x N``
    :param cost_aggregation: ``"mean"``, ``"max"``, ``"quantile"`` or ``"mean_std"``
    :param cost_quantile: the quantile ``q`` in ``(0, 1]`` of ``"quantile"``
    :param cost_std_weight: the weight ``beta >= 0`` of the particles' std in ``"mean_std"``
    :return: planned costs ``...`` (e.g. ``B x N``), differentiable (finite gradients also where every particle
        has the same cost)
    """
    q, beta = check_cost_aggregation(cost_aggregation, cost_quantile, cost_std_weight)
    if cost_aggregation == "mean":
        return particle_costs.mean(dim=0)
    if cost_aggregation == "max":
        return particle_costs.amax(dim=0)
    if cost_aggregation == "quantile":
        return th.quantile(particle_costs, q, dim=0)
    mean = particle_costs.mean(dim=0)
    var = (particle_costs - mean).pow(2).mean(dim=0)
    spread = var > 0
    std = th.where(spread, th.where(spread, var, th.ones_like(var)).sqrt(), th.zeros_like(var))  # sqrt'(0) is inf
    return mean + beta * std



def model_rollout(
    dynamics: ProbabilisticEnsemble | StructuredDynamics,
    obs0: th.Tensor,
    actions: th.Tensor,
    reward_fn: TransitionFn,
    cost_fn: TransitionFn,
    gamma: float = 1.0,
    n_particles: int | None = None,
    propagation: str = "tsinf",
    cost_aggregation: str = "mean",
    cost_quantile: float = 0.9,
    cost_std_weight: float = 1.0,
    generator: th.Generator | None = None,
    deterministic: bool = False,
    noise: th.Tensor | None = None,
) -> tuple[th.Tensor, th.Tensor]:
    """Roll candidate action sequences through the ensemble and score them.

    All ``P * B * N`` particles advance together: one batched :meth:`ProbabilisticEnsemble.step`
    per horizon step. Only the running state and the running sums are kept (autograd keeps what
    the backward pass needs). Gradients flow to ``actions`` and ``obs0``. Episode ends inside the
    horizon are not modelled.

    :param dynamics: the fitted ensemble (or one on a :class:`~sb3_cdcem.common.models.structure.ModelStructure`)
    :param obs0: start observations ``B x O``
    :param actions: action sequences ``B x N x H x A``
    :param reward_fn: reward of a transition, ``(M x O, M x A, M x O) -> M``
    :param cost_fn: expected constraint cost of a transition, ``(M x O, M x A, M x O) -> M``
    :param gamma: discount of the planned return (the cost is not discounted)
    :param n_particles: particles ``P`` per action sequence (default: ``dynamics.n_elites``)
    :param propagation: ``"tsinf"``, ``"ts1"`` or ``"expectation"`` (see :meth:`ProbabilisticEnsemble.step`)
    :param cost_aggregation: ``"mean"`` over particles, ``"max"`` (worst particle, the RCE rule), ``"quantile"``
        (the upper ``cost_quantile``-quantile of the particles) or ``"mean_std"`` (mean plus ``cost_std_weight``
        stds of the particles); see the module docstring
    :param cost_quantile: the quantile ``q`` in ``(0, 1]`` of ``"quantile"`` (1.0 equals ``"max"``)
    :param cost_std_weight: the weight ``beta >= 0`` of the particles' std in ``"mean_std"``
    :param generator: random generator for member choice and noise
    :param deterministic: propagate the predicted means without noise
    :param noise: standard normal noise of the transitions, to reuse the same draws across calls (common
        random numbers across planner iterations): ``H x (P * B * N) x T`` in the particle layout, or
        ``H x P x 1 x T``, one draw per particle index shared by every action sequence (common random numbers
        across candidates too); ``T`` is ``dynamics.target_dim`` (``O`` for a delta model); drawn from
        ``generator`` when None
    :return: planned return ``sum_t gamma^t r_t`` averaged over particles, ``B x N``; and planned cost
        ``sum_t c_t`` aggregated over particles by ``cost_aggregation``, ``B x N``
    """
    if obs0.ndim != 2 or actions.ndim != 4 or actions.shape[0] != obs0.shape[0]:
        raise ValueError(
            f"model_rollout needs obs0 B x O and actions B x N x H x A with the same B, got {tuple(obs0.shape)} "
            f"and {tuple(actions.shape)}."
        )
    if obs0.shape[1] != dynamics.obs_dim or actions.shape[3] != dynamics.action_dim:
        raise ValueError(
            f"obs0 must end with obs_dim={dynamics.obs_dim} and actions with action_dim={dynamics.action_dim}, "
            f"got {tuple(obs0.shape)} and {tuple(actions.shape)}."
        )
    if propagation not in PROPAGATIONS:
        raise ValueError(f"Unknown propagation {propagation!r}; use one of {PROPAGATIONS}.")
    check_cost_aggregation(cost_aggregation, cost_quantile, cost_std_weight)
    n_el = dynamics.n_elites
    n_part = n_el if n_particles is None else int(n_particles)
    if n_part < 1:
        raise ValueError(f"n_particles must be >= 1, got {n_particles}.")
    b, n, horizon, a_dim = actions.shape
    bn, m = b * n, n_part * b * n

    t_dim = dynamics.target_dim  # the size of a transition's noise: O for a delta model
    if noise is not None and noise.shape not in ((horizon, m, t_dim), (horizon, n_part, 1, t_dim)):
        raise ValueError(
            f"noise must have shape H x (P*B*N) x T = {(horizon, m, t_dim)} or H x P x 1 x T = "
            f"{(horizon, n_part, 1, t_dim)}, got {tuple(noise.shape)}."
        )
    member_idx = None
    if propagation == "tsinf" and n_part % n_el != 0:
        member_idx = (th.arange(n_part, device=obs0.device) % n_el).repeat_interleave(bn)

    folded = dynamics.fold_weights()  # once per rollout, not once per step
    state = obs0.unsqueeze(1).expand(b, n, -1).reshape(1, bn, -1).expand(n_part, -1, -1).reshape(m, -1)
    ret = obs0.new_zeros(n_part, b, n)
    cost = obs0.new_zeros(n_part, b, n)
    discount = 1.0
    for t in range(horizon):
        act = actions[:, :, t].reshape(1, bn, a_dim).expand(n_part, -1, -1).reshape(m, a_dim)
        next_state = dynamics.step(
            state, act, propagation, member_idx=member_idx, generator=generator, deterministic=deterministic,
            noise=None if noise is None else noise[t], folded=folded,
        )
        ret = ret + discount * reward_fn(state, act, next_state).reshape(n_part, b, n)
        cost = cost + cost_fn(state, act, next_state).reshape(n_part, b, n)
        state, discount = next_state, discount * gamma
    return ret.mean(dim=0), aggregate_cost(cost, cost_aggregation, cost_quantile, cost_std_weight)
