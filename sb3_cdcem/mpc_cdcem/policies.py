"""Policies of MPC-CDCEM: the models, the latent action decoder and the planner in one module."""

from sb3_cdcem.common.mpc.policies import MPCPolicy

MlpPolicy = MPCPolicy

__all__ = ["MlpPolicy", "MPCPolicy"]
