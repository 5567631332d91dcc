"""Differentiable model rollouts: the planning objectives of (constrained) CEM.

Particle layout: for ``B`` start states, ``N`` candidate action sequences each and ``P``
particles per sequence, the ``M = P * B * N`` particles are stacked particle-major: row
``m = p * (B * N) + b * N + n``. With ``"tsinf"`` propagation particle ``p`` keeps elite
``p // (P / n_elites)`` when ``P`` is a multiple of ``n_elites`` (equal contiguous blocks, the
fast path of :meth:`ProbabilisticEnsemble.step`), else elite ``p % n_elites``.
"""

from __future__ import annotations

import torch as th

from sb3_cdcem.common.models.ensemble import ProbabilisticEnsemble
from sb3_cdcem.common.models.structure import StructuredDynamics
from sb3_cdcem.common.type_aliases import COST_AGGREGATIONS, PROPAGATIONS, TransitionFn

"""``fn(obs: ... x O, action: ... x A, next_obs: ... x O) -> ...`` on torch tensors."""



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
    :param cost_aggregation: ``"mean"`` over particles, or ``"max"`` (worst particle, the RCE rule)
    :param generator: random generator for member choice and noise
    :param deterministic: propagate the predicted means without noise
    :param noise: standard normal noise of the transitions, to reuse the same draws across calls (common
        random numbers across planner iterations): ``H x (P * B * N) x T`` in the particle layout, or
        ``H x P x 1 x T``, one draw per particle index shared by every action sequence (common random numbers
        across candidates too); ``T`` is ``dynamics.target_dim`` (``O`` for a delta model); drawn from
        ``generator`` when None
    :return: planned return ``sum_t gamma^t r_t`` averaged over particles, ``B x N``; and planned cost
        ``sum_t c_t`` averaged (``"mean"``) or maximised (``"max"``) over particles, ``B x N``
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
    if cost_aggregation not in COST_AGGREGATIONS:
        raise ValueError(f"Unknown cost_aggregation {cost_aggregation!r}; use one of {COST_AGGREGATIONS}.")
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
    planned_cost = cost.mean(dim=0) if cost_aggregation == "mean" else cost.amax(dim=0)
    return ret.mean(dim=0), planned_cost
