"""Policies of CPO: SB3's actor-critic plus a cost critic."""

from sb3_cdcem.common.on_policy.policies import CostActorCriticPolicy

MlpPolicy = CostActorCriticPolicy

__all__ = ["MlpPolicy"]
