"""The planner (pure torch, no SB3 import).

* :mod:`~sb3_cdcem.common.planning.cem`: :func:`cem_optimize`, the one CEM core (plain, soft-constrained CDCEM,
  hard CCE / RCE), a pure function of an objective;
* :mod:`~sb3_cdcem.common.planning.lml`: the limited multi-label projection (soft top-k);
* :mod:`~sb3_cdcem.common.planning.rollout`: planned return and cost of action sequences under a model;
* :mod:`~sb3_cdcem.common.planning.decoder`: the latent action decoder of DCEM.
"""

from sb3_cdcem.common.planning.cem import CEMConfig, CEMInfo, cem_optimize, elite_weights

__all__ = ["CEMConfig", "CEMInfo", "cem_optimize", "elite_weights"]
