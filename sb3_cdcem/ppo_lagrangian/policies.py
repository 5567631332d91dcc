"""Policies of PPO-Lagrangian: SB3's actor-critic plus a cost critic."""

from sb3_cdcem.common.cost_policies import CostActorCriticPolicy

MlpPolicy = CostActorCriticPolicy

__all__ = ["MlpPolicy"]
