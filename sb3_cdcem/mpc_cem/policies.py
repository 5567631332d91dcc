"""Policies of MPC-CEM: the models and the planner (no decoder: plans in the full action space)."""

from sb3_cdcem.common.mpc.policies import MPCPolicy

MlpPolicy = MPCPolicy

__all__ = ["MlpPolicy", "MPCPolicy"]
