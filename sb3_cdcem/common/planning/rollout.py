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

With ``cost_particles="members"`` (``"tsinf"`` only) the planned cost is read off ``E = n_elites`` extra particles
instead, one per elite member, each propagated on its member's predicted mean (no transition noise): the
aggregation is then over the members' mean paths, the models' disagreement alone, while the return is still the
mean over the ``P`` sampled particles. The ``P + E`` particles advance in the same batched steps, each keeping its
member (with ``P`` a multiple of ``E``: member-major blocks of ``P / E + 1``, the mean particle last in each).
"""

from __future__ import annotations

import torch as th

from sb3_cdcem.common.models.ensemble import ProbabilisticEnsemble
from sb3_cdcem.common.models.structure import StructuredDynamics
from sb3_cdcem.common.models.training import rand_device
from sb3_cdcem.common.type_aliases import COST_AGGREGATIONS, COST_PARTICLES, PROPAGATIONS, TransitionFn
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


def check_cost_particles(cost_particles: str, propagation: str) -> None:
    """Raise a ``ValueError`` naming a wrong ``cost_particles`` setting (or one its ``propagation`` cannot serve).

    :param cost_particles: one of ``COST_PARTICLES``
    :param propagation: the rollouts' propagation; ``"members"`` needs ``"tsinf"``
    """
    if cost_particles not in COST_PARTICLES:
        raise ValueError(f"Unknown cost_particles {cost_particles!r}; use one of {COST_PARTICLES}.")
    if cost_particles == "members" and propagation != "tsinf":
        raise ValueError(
            f"cost_particles='members' needs propagation='tsinf' (particles that keep their member), got "
            f"{propagation!r}; use propagation='tsinf' or cost_particles='sampled'."
        )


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
    cost_particles: str = "sampled",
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
        ``generator`` when None; with ``cost_particles="members"`` it is the ``P`` sampled particles' noise (the
        extra particles have none)
    :param cost_particles: ``"sampled"`` (the cost is aggregated over the particles of the return) or ``"members"``
        (over one noise-free particle per elite member; ``"tsinf"`` only): see the module docstring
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
    check_cost_particles(cost_particles, propagation)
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
    n_sim = n_part
    sampled_pos = mean_pos = None
    if cost_particles == "members":
        # P sampled particles and E = n_elites mean particles (one per member), simulated together. With P a multiple
        # of E: member-major blocks of P / E + 1 (member e's sampled particles, then its mean particle), the fast
        # path of the ensemble; otherwise the plain layout's members for the sampled ones and P + e for the means.
        n_sim = n_part + n_el
        arange = th.arange(n_sim, device=obs0.device)
        if n_part % n_el == 0:
            block = n_part // n_el + 1
            is_mean = arange % block == block - 1
            member_idx = None
        else:
            is_mean = arange >= n_part
            member_idx = th.cat([th.arange(n_part, device=obs0.device) % n_el,
                                 th.arange(n_el, device=obs0.device)]).repeat_interleave(bn)
        sampled_pos, mean_pos = arange[~is_mean], arange[is_mean]
        if noise is None and not deterministic:
            noise = th.randn(horizon, m, t_dim, generator=generator, device=rand_device(generator, obs0.device))
            noise = noise.to(obs0.device, obs0.dtype)
        if noise is not None:  # the mean particles get none
            per_particle = noise.reshape(horizon, n_part, -1, t_dim)  # H x P x (B*N or 1) x T
            full = per_particle.new_zeros((horizon, n_sim) + per_particle.shape[2:])
            full[:, sampled_pos] = per_particle
            noise = full.reshape(horizon, -1, t_dim) if noise.ndim == 3 else full
    m_sim = n_sim * bn

    folded = dynamics.fold_weights()  # once per rollout, not once per step
    state = obs0.unsqueeze(1).expand(b, n, -1).reshape(1, bn, -1).expand(n_sim, -1, -1).reshape(m_sim, -1)
    ret = obs0.new_zeros(n_sim, b, n)
    cost = obs0.new_zeros(n_sim, b, n)
    discount = 1.0
    for t in range(horizon):
        act = actions[:, :, t].reshape(1, bn, a_dim).expand(n_sim, -1, -1).reshape(m_sim, a_dim)
        next_state = dynamics.step(
            state, act, propagation, member_idx=member_idx, generator=generator, deterministic=deterministic,
            noise=None if noise is None else noise[t], folded=folded,
        )
        ret = ret + discount * reward_fn(state, act, next_state).reshape(n_sim, b, n)
        cost = cost + cost_fn(state, act, next_state).reshape(n_sim, b, n)
        state, discount = next_state, discount * gamma
    if sampled_pos is not None and mean_pos is not None:
        ret, cost = ret[sampled_pos], cost[mean_pos]
    return ret.mean(dim=0), aggregate_cost(cost, cost_aggregation, cost_quantile, cost_std_weight)
