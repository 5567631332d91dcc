"""Constrained Policy Optimization (Achiam et al. 2017)."""

from sb3_cdcem.cpo.cpo import CPO, cpo_line_search, cpo_step_direction
from sb3_cdcem.cpo.policies import MlpPolicy

__all__ = ["CPO", "MlpPolicy", "cpo_line_search", "cpo_step_direction"]
