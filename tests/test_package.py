"""Tests of the package's import surface: ids registered on import, a light import, the public paths."""

from __future__ import annotations

import subprocess
import sys


def test_import_registers_env_ids_and_stays_light() -> None:
    code = (
        "import sys, sb3_cdcem, gymnasium as gym\n"
        "ids = {'SafeHazardPoint-v0', 'SafePointGoal1-v0', 'SafeBuildingComfort-v0', 'SafeHalfCheetahVelocity-v1'}\n"
        "missing = ids - set(gym.registry)\n"
        "assert not missing, missing\n"
        "heavy = [m for m in ('torch', 'mujoco', 'stable_baselines3') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_readme_snippet_without_envs_import() -> None:
    # The README's on-policy snippet builds its algorithm from an id right after `from sb3_cdcem import ...`.
    code = (
        "from sb3_cdcem import PPOLagrangian\n"
        "model = PPOLagrangian('MlpPolicy', 'SafeHazardPoint-v0', n_steps=64, batch_size=32, cost_limit=1.0)\n"
        "model.learn(64)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr


def test_public_layout_imports() -> None:
    import sb3_cdcem.common.callbacks
    import sb3_cdcem.common.env_util
    import sb3_cdcem.common.evaluation
    import sb3_cdcem.common.models
    import sb3_cdcem.common.monitor
    import sb3_cdcem.common.mpc.base
    import sb3_cdcem.common.on_policy.base
    import sb3_cdcem.common.planning
    import sb3_cdcem.common.type_aliases
    import sb3_cdcem.common.utils
    import sb3_cdcem.envs.building
    import sb3_cdcem.envs.point_goal
    import sb3_cdcem.zoo  # noqa: F401
    from sb3_cdcem.envs.building import BuildingEnv, NSUController
    from sb3_cdcem.envs.point_goal import PointGoalEnv, PointGoalStructure

    assert BuildingEnv.__module__ == "sb3_cdcem.envs.building.env"
    assert NSUController.__module__ == "sb3_cdcem.envs.building.controllers"
    assert PointGoalEnv.__module__ == "sb3_cdcem.envs.point_goal.env"
    assert PointGoalStructure.__module__ == "sb3_cdcem.envs.point_goal.structure"


def test_planning_and_models_do_not_import_stable_baselines3() -> None:
    code = (
        "import sys\n"
        "import sb3_cdcem.common.planning.cem, sb3_cdcem.common.planning.rollout, sb3_cdcem.common.planning.decoder\n"
        "import sb3_cdcem.common.models\n"
        "assert 'stable_baselines3' not in sys.modules, 'the planner and the models must stay pure torch'\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
