"""Environments of sb3-cdcem.

Importing this module registers every environment with gymnasium. Every environment
follows the *cost-signal contract*: ``step`` returns the gymnasium 5-tuple and puts the
per-step constraint cost in ``info["cost"]`` (a float, ``0.0`` when safe).
Entry points are strings, so each module is imported only when its environment is made.

Besides this package's ids (:data:`SAFE_ENV_IDS`), the tasks that Safety-Gymnasium also has are registered
under Safety-Gymnasium's names in the ``sb3_cdcem`` namespace (:data:`SAFETY_GYMNASIUM_IDS`), e.g.
``gymnasium.make("sb3_cdcem/SafetyPointGoal1-v0")``; ``docs/envs.md`` lists how they differ.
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

NAMESPACE = "sb3_cdcem"
"""Namespace of the ids registered under Safety-Gymnasium's names."""

_SAFETY_GYMNASIUM_ENVS: dict[str, tuple[str, str, dict]] = {
    # Safety-Gymnasium name: (our closest id, entry point, kwargs). Point-Goal: the same env and observation.
    **{f"SafetyPointGoal{level}-v0": (f"SafePointGoal{level}-v0", "sb3_cdcem.envs.point_goal:PointGoalEnv",
                                      {"level": level}) for level in (0, 1, 2)},
    # Velocity v1: Safety-Gymnasium builds them on gymnasium's v4 robots (ours, Safe*Velocity-v1, on v5).
    **{f"Safety{robot}Velocity-v1": (f"Safe{robot}Velocity-v1", "sb3_cdcem.envs.velocity:make_velocity_env",
                                     {"base_id": f"{robot}-v4"})
       for robot in ("HalfCheetah", "Hopper", "Swimmer", "Walker2d", "Ant", "Humanoid")},
}

for _env_id, (_entry_point, _kwargs) in _ENVS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, kwargs=_kwargs)
for _name, (_, _entry_point, _kwargs) in _SAFETY_GYMNASIUM_ENVS.items():
    if f"{NAMESPACE}/{_name}" not in registry:
        register(id=f"{NAMESPACE}/{_name}", entry_point=_entry_point, kwargs=_kwargs)

__all__ = ["NAMESPACE", "SAFETY_GYMNASIUM_IDS", "SAFE_ENV_IDS"]

SAFE_ENV_IDS: tuple[str, ...] = tuple(_ENVS)
"""This package's own ids."""

SAFETY_GYMNASIUM_IDS: dict[str, str] = {f"{NAMESPACE}/{name}": ours
                                        for name, (ours, _, _) in _SAFETY_GYMNASIUM_ENVS.items()}
"""Ids under Safety-Gymnasium's names (``"sb3_cdcem/SafetyPointGoal1-v0"``) and this package's closest id of each."""
