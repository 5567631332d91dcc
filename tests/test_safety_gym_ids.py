"""The ids registered under Safety-Gymnasium's names (``sb3_cdcem/Safety*``)."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest

from sb3_cdcem.envs import NAMESPACE, SAFE_ENV_IDS, SAFETY_GYMNASIUM_IDS
from sb3_cdcem.envs.velocity import PLANAR_ROBOTS, VELOCITY_THRESHOLDS

POINT_GOAL = [f"{NAMESPACE}/SafetyPointGoal{level}-v0" for level in (0, 1, 2)]
VELOCITY = [f"{NAMESPACE}/Safety{robot}Velocity-v1" for robot in VELOCITY_THRESHOLDS]
# Observation sizes of gymnasium's v4 robots (Safety-Gymnasium's velocity tasks) and of the lidar Point-Goal.
OBS_DIMS = {"HalfCheetah": 17, "Hopper": 11, "Swimmer": 8, "Walker2d": 17, "Ant": 27, "Humanoid": 376}


def test_every_safety_gymnasium_name_is_registered_and_maps_to_one_of_ours() -> None:
    assert sorted(SAFETY_GYMNASIUM_IDS) == sorted(POINT_GOAL + VELOCITY)
    assert set(SAFETY_GYMNASIUM_IDS.values()) <= set(SAFE_ENV_IDS)
    for env_id in SAFETY_GYMNASIUM_IDS:
        spec = gymnasium.spec(env_id)
        assert spec.namespace == NAMESPACE
        assert isinstance(spec.entry_point, str)  # registration imports nothing


@pytest.mark.parametrize("env_id", POINT_GOAL + VELOCITY)
def test_makes_resets_steps_and_reports_cost(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # no "v4 is out of date" for a name asked for on purpose
        env = gymnasium.make(env_id)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert isinstance(info["cost"], float) and info["cost"] in (0.0, 1.0)
        assert np.isfinite(reward)
        if terminated or truncated:
            break
    assert env.spec is not None and env.spec.max_episode_steps in (None, 1000)
    env.close()


@pytest.mark.parametrize("robot", sorted(VELOCITY_THRESHOLDS))
def test_velocity_names_use_the_v4_robots_with_safety_gymnasium_thresholds(robot: str) -> None:
    env = gymnasium.make(f"{NAMESPACE}/Safety{robot}Velocity-v1")
    inner = env.unwrapped
    assert type(inner).__module__.endswith("_v4"), type(inner).__module__
    assert env.observation_space.shape == (OBS_DIMS[robot],)
    wrapper = env
    while not hasattr(wrapper, "threshold"):
        wrapper = wrapper.env  # type: ignore[attr-defined]
    assert wrapper.threshold == VELOCITY_THRESHOLDS[robot]
    assert wrapper.planar == (robot in PLANAR_ROBOTS)
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    speed = np.hypot(info["x_velocity"], info["y_velocity"]) if robot in PLANAR_ROBOTS else info["x_velocity"]
    assert info["velocity_for_cost"] == pytest.approx(speed)
    assert info["cost"] == float(speed > VELOCITY_THRESHOLDS[robot])
    env.close()


def test_point_goal_names_are_the_lidar_point_goal_of_each_level() -> None:
    for level, dims in ((0, 28), (1, 60), (2, 60)):
        ours = gymnasium.make(f"SafePointGoal{level}-v0")
        theirs = gymnasium.make(f"{NAMESPACE}/SafetyPointGoal{level}-v0")
        assert theirs.observation_space.shape == ours.observation_space.shape == (dims,)
        o1, _ = ours.reset(seed=5)
        o2, _ = theirs.reset(seed=5)
        np.testing.assert_array_equal(o1, o2)
        action = np.array([0.5, -0.2], dtype=np.float32)
        s1, s2 = ours.step(action), theirs.step(action)
        np.testing.assert_array_equal(s1[0], s2[0])
        assert s1[1] == s2[1] and s1[4]["cost"] == s2[4]["cost"]
