"""Environments of sb3-cdcem.

Importing this module registers every environment with gymnasium. Every environment
follows the *cost-signal contract*: ``step`` returns the gymnasium 5-tuple and puts the
per-step constraint cost in ``info["cost"]`` (a float, ``0.0`` when safe).
Entry points are strings, so each module is imported only when its environment is made.
"""

from gymnasium.envs.registration import register, registry

_ENVS: dict[str, tuple[str, dict]] = {
    # Small, fast 2-D task for tests and demos (hazard disc between start and goal).
    "SafeHazardPoint-v0": ("sb3_cdcem.envs.hazard_point:HazardPointEnv", {}),
    # Safety-Gymnasium-compatible Point-Goal on MuJoCo, levels 0, 1, 2.
    "SafePointGoal0-v0": ("sb3_cdcem.envs.point_goal:PointGoalEnv", {"level": 0}),
    "SafePointGoal1-v0": ("sb3_cdcem.envs.point_goal:PointGoalEnv", {"level": 1}),
    "SafePointGoal2-v0": ("sb3_cdcem.envs.point_goal:PointGoalEnv", {"level": 2}),
    # Gymnasium MuJoCo locomotion with Safety-Gymnasium's velocity costs.
    "SafeHalfCheetahVelocity-v1": ("sb3_cdcem.envs.velocity:make_velocity_env", {"base_id": "HalfCheetah-v5"}),
    "SafeHopperVelocity-v1": ("sb3_cdcem.envs.velocity:make_velocity_env", {"base_id": "Hopper-v5"}),
    "SafeSwimmerVelocity-v1": ("sb3_cdcem.envs.velocity:make_velocity_env", {"base_id": "Swimmer-v5"}),
    "SafeWalker2dVelocity-v1": ("sb3_cdcem.envs.velocity:make_velocity_env", {"base_id": "Walker2d-v5"}),
    "SafeAntVelocity-v1": ("sb3_cdcem.envs.velocity:make_velocity_env", {"base_id": "Ant-v5"}),
    "SafeHumanoidVelocity-v1": ("sb3_cdcem.envs.velocity:make_velocity_env", {"base_id": "Humanoid-v5"}),
    # Building HVAC energy task (reduced-order DOE large office).
    "SafeBuildingComfort-v0": ("sb3_cdcem.envs.building:BuildingEnv", {"mode": "comfort"}),
    "SafeBuildingChiller-v0": ("sb3_cdcem.envs.building:BuildingEnv", {"mode": "chiller"}),
}

for _env_id, (_entry_point, _kwargs) in _ENVS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, kwargs=_kwargs)

__all__ = ["SAFE_ENV_IDS"]

SAFE_ENV_IDS: tuple[str, ...] = tuple(_ENVS)
