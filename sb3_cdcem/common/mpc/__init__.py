"""The SB3 side of the MPC algorithms ``MPCCDCEM`` and ``MPCCEM``.

* :mod:`~sb3_cdcem.common.mpc.base`: :class:`BaseMPC`, Algorithm 1 of the paper as an SB3 ``BaseAlgorithm``;
* :mod:`~sb3_cdcem.common.mpc.policies`: :class:`MPCPolicy`, the models, decoder and planner of an agent;
* :mod:`~sb3_cdcem.common.mpc.buffers`: :class:`CostReplayBuffer`, a replay buffer that stores the cost;
* :mod:`~sb3_cdcem.common.mpc.env_functions`: what the env offers the planner.
"""
