"""The SB3 side of the on-policy constrained algorithms ``CPO`` and ``PPOLagrangian``.

* :mod:`~sb3_cdcem.common.on_policy.base`: :class:`ConstrainedOnPolicyAlgorithm`, their base class (settings
  checks, cost-aware rollouts, episodic-cost tracking, the multiplier);
* :mod:`~sb3_cdcem.common.on_policy.buffers`: :class:`CostRolloutBuffer`, GAE for reward and cost;
* :mod:`~sb3_cdcem.common.on_policy.policies`: :class:`CostActorCriticPolicy`, an actor-critic with a cost critic;
* :mod:`~sb3_cdcem.common.on_policy.lagrange`: :class:`LagrangeMultiplier` (gradient and PID updates).
"""
