"""PPO-Lagrangian (Ray et al. 2019): PPO on a Lagrangian-penalised advantage."""

from sb3_cdcem.ppo_lagrangian.policies import MlpPolicy
from sb3_cdcem.ppo_lagrangian.ppo_lagrangian import PPOLagrangian

__all__ = ["MlpPolicy", "PPOLagrangian"]
