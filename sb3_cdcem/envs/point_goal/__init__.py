"""The Safety-Gymnasium-compatible Point-Goal task (levels 0, 1, 2) on MuJoCo, and its pieces.

* :mod:`~sb3_cdcem.envs.point_goal.env`: :class:`PointGoalEnv`, the gymnasium environment;
* :mod:`~sb3_cdcem.envs.point_goal.world`: level layouts, Safety-Gymnasium's constants, the MJCF builder;
* :mod:`~sb3_cdcem.envs.point_goal.lidar`: the pseudo-lidar sensors;
* :mod:`~sb3_cdcem.envs.point_goal.topdown`: the OpenGL-free top-down renderer;
* :mod:`~sb3_cdcem.envs.point_goal.structure`: :class:`PointGoalStructure`, the known part of a transition.
"""

from sb3_cdcem.envs.point_goal.env import PointGoalEnv
from sb3_cdcem.envs.point_goal.structure import PointGoalStructure
from sb3_cdcem.envs.point_goal.world import LEVELS, LevelConfig

__all__ = ["LEVELS", "LevelConfig", "PointGoalEnv", "PointGoalStructure"]
