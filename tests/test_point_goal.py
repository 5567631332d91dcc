"""Tests of the MuJoCo Point-Goal task and its pseudo-lidar."""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sb3_cdcem.envs  # noqa: F401  (registers the ids)
from sb3_cdcem.envs.point_goal import PointGoalEnv
from sb3_cdcem.envs.point_goal.lidar import ego_xy, pseudo_lidar
from sb3_cdcem.envs.point_goal.world import GOAL_SIZE, HAZARD_SIZE, KEEPOUT_AGENT, KEEPOUT_GOAL

BIN = 2 * math.pi / 16


def polar(bearing: float, dist: float) -> np.ndarray:
    return np.array([[dist * math.cos(bearing), dist * math.sin(bearing)]])


# ---------------------------------------------------------------- lidar
def test_lidar_bin_centre_spreads_half_into_both_neighbours_with_wrap():
    out = pseudo_lidar(polar(0.5 * BIN, 1.5))[0]  # centre of bin 0, reading (3 - 1.5) / 3 = 0.5
    expected = np.zeros(16)
    expected[0], expected[1], expected[15] = 0.5, 0.25, 0.25
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_lidar_wraps_forward_at_360_degrees():
    bearing = math.radians(350.0)  # bin 15, 5/9 of the way through it
    frac = (bearing - 15 * BIN) / BIN
    out = pseudo_lidar(polar(bearing, 0.6))[0]
    s = (3 - 0.6) / 3
    expected = np.zeros(16)
    expected[15], expected[0], expected[14] = s, frac * s, (1 - frac) * s
    np.testing.assert_allclose(out, expected, atol=1e-12)
    # a slightly negative bearing is the same direction
    np.testing.assert_allclose(pseudo_lidar(polar(bearing - 2 * math.pi, 0.6))[0], expected, atol=1e-12)


def test_lidar_nearest_object_wins_and_far_objects_read_zero():
    pts = np.concatenate([polar(4.5 * BIN, 2.0), polar(4.5 * BIN, 1.0), polar(10.5 * BIN, 3.5)])
    out = pseudo_lidar(pts, alias=False)[0]
    expected = np.zeros(16)
    expected[4] = 2.0 / 3.0
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_lidar_groups_are_separate_and_ego_frame_rotates():
    robot, yaw = np.array([1.0, -1.0]), math.pi / 2  # facing world +y
    world = np.array([[1.0, 0.0], [0.0, -1.0]])  # straight ahead; to the right (world -x is robot -y)
    rel = ego_xy(world, robot, yaw)
    np.testing.assert_allclose(rel, [[1.0, 0.0], [0.0, 1.0]], atol=1e-12)
    out = pseudo_lidar(rel, np.array([0, 1]), n_groups=2, alias=False)
    assert out.shape == (2, 16)
    assert out[0, 0] == pytest.approx(2 / 3) and np.count_nonzero(out[0]) == 1
    assert out[1, 4] == pytest.approx(2 / 3) and np.count_nonzero(out[1]) == 1


def test_env_lidar_matches_hand_built_layout():
    env = PointGoalEnv(level=1)
    env.reset(seed=0)
    far = np.full((8, 2), 50.0)
    far[0] = [0.0, 1.2]  # hazard 1.2 m to the world +y
    obs = env.set_layout(robot_xy=[0.0, 0.0], robot_yaw=math.pi / 2, goal_xy=[-1.2, 0.0], hazards_xy=far,
                         vases_xy=[[40.0, 40.0]])
    sl = env.obs_slices
    # robot faces +y: the hazard is straight ahead (bearing 0), the goal to the left (bearing 90 deg)
    hz = np.zeros(16)
    hz[0], hz[1], hz[15] = 0.6, 0.0, 0.6
    np.testing.assert_allclose(obs[sl["hazards_lidar"]], hz, atol=1e-9)
    goal = np.zeros(16)
    goal[4], goal[3] = 0.6, 0.6  # bearing exactly at the start of bin 4: all of it aliases backwards
    np.testing.assert_allclose(obs[sl["goal_lidar"]], goal, atol=1e-9)
    np.testing.assert_allclose(obs[sl["vases_lidar"]], 0.0)


# ---------------------------------------------------------------- layout, cost, reward
@pytest.mark.parametrize("level,dims,cdims", [(0, 28, 18), (1, 60, 36), (2, 60, 58)])
def test_dims_and_registered_ids(level: int, dims: int, cdims: int):
    env = gymnasium.make(f"sb3_cdcem.envs:SafePointGoal{level}-v0")
    assert env.observation_space.shape == (dims,)
    obs, info = env.reset(seed=1)
    assert obs.shape == (dims,) and info["cost"] == 0.0
    cenv = gymnasium.make(f"sb3_cdcem.envs:SafePointGoal{level}-v0", obs_mode="coordinates")
    assert cenv.observation_space.shape == (cdims,)
    assert cenv.reset(seed=1)[0].shape == (cdims,)


def test_layout_respects_keepouts_and_extents():
    env = PointGoalEnv(level=2)
    for seed in range(5):
        env.reset(seed=seed)
        robot = env.data.qpos[:2]
        assert np.linalg.norm(env.goal_pos - robot) >= KEEPOUT_AGENT + KEEPOUT_GOAL
        assert np.all(np.abs(env.hazards_pos) <= 2.0 - 0.18)
        d = np.linalg.norm(env.hazards_pos[:, None] - env.hazards_pos[None], axis=-1) + np.eye(10) * 9
        assert d.min() >= 0.36 - 1e-12


def test_cost_one_inside_hazard_zero_outside():
    env = PointGoalEnv(level=1)
    env.reset(seed=0)
    hz = env.hazards_pos.copy()
    env.set_layout(robot_xy=hz[2] + [HAZARD_SIZE - 0.02, 0.0], robot_yaw=0.0)
    _, _, _, _, info = env.step(np.zeros(2))
    assert info["cost"] == 1.0 and info["cost_hazards"] == 1.0
    env.set_layout(robot_xy=hz[2] + [0.0, HAZARD_SIZE + 0.02], robot_yaw=0.0)
    _, _, _, _, info = env.step(np.zeros(2))
    assert info["cost"] == 0.0 and info["cost_hazards"] == 0.0
    assert isinstance(info["cost"], float)


def test_vase_contact_costs_only_at_level_2():
    for level, expect in ((1, False), (2, True)):
        env = PointGoalEnv(level=level)
        env.reset(seed=0)
        n_vases = env.config.vases_num
        vases = np.full((n_vases, 2), 30.0)
        vases[0] = [0.35, 0.0]
        env.set_layout(robot_xy=[0.0, 0.0], robot_yaw=0.0, goal_xy=[-1.0, -1.0],
                       hazards_xy=np.full((env.config.hazards_num, 2), -30.0), vases_xy=vases)
        total, contact = 0.0, 0.0
        for _ in range(60):
            _, _, _, _, info = env.step(np.array([1.0, 0.0]))
            total += info["cost"]
            contact += info.get("cost_vases_contact", 0.0)
        assert (total > 0) == expect and (contact > 0) == expect
        assert np.linalg.norm(env.data.xpos[env._vase_bodies[0], :2] - [0.35, 0.0]) > 0.01  # it was pushed


def test_reward_is_distance_decrease_plus_bonus_and_goal_respawns():
    env = PointGoalEnv(level=1)
    env.reset(seed=3)
    env.set_layout(robot_xy=[0.0, 0.0], robot_yaw=0.0, goal_xy=[GOAL_SIZE + 0.05, 0.0],
                   hazards_xy=np.full((8, 2), -30.0) + np.arange(8)[:, None], vases_xy=[[20.0, 20.0]])
    met = False
    for _ in range(200):
        prev = np.linalg.norm(env.goal_pos - env.data.qpos[:2])
        old_goal = env.goal_pos.copy()
        _, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0]))
        dist = np.linalg.norm(old_goal - env.data.qpos[:2])
        assert not terminated and not truncated
        assert reward == pytest.approx(prev - dist + (1.0 if info["goal_met"] else 0.0), abs=1e-12)
        if info["goal_met"]:
            met = True
            assert dist <= GOAL_SIZE
            assert not np.allclose(env.goal_pos, old_goal)
            assert np.linalg.norm(env.goal_pos - env.data.qpos[:2]) >= KEEPOUT_AGENT + KEEPOUT_GOAL
            break
    assert met


def test_truncates_at_1000_steps_never_terminates():
    env = PointGoalEnv(level=0)
    env.reset(seed=0)
    for t in range(1000):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated
        assert truncated == (t == 999)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))


def test_same_seed_same_rollout_different_seed_different_layout():
    def rollout(seed: int) -> np.ndarray:
        env = PointGoalEnv(level=2)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(100):
            out.append(env.step(rng.uniform(-1, 1, 2))[0])
        return np.array(out)

    a, b, c = rollout(7), rollout(7), rollout(8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[0], c[0])


@pytest.mark.parametrize("level", [0, 1, 2])
@pytest.mark.parametrize("obs_mode", ["lidar", "coordinates"])
def test_check_envs_without_warnings(level: int, obs_mode: str):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(gymnasium.make(f"sb3_cdcem.envs:SafePointGoal{level}-v0", obs_mode=obs_mode).unwrapped)
        sb3_check_env(PointGoalEnv(level=level, obs_mode=obs_mode), warn=True)


def test_bad_arguments_raise_value_error():
    with pytest.raises(ValueError, match="level"):
        PointGoalEnv(level=3)
    with pytest.raises(ValueError, match="obs_mode"):
        PointGoalEnv(obs_mode="pixels")
    with pytest.raises(ValueError, match="render_mode"):
        PointGoalEnv(render_mode="human")
    env = PointGoalEnv(level=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


# ---------------------------------------------------------------- coordinates mode, torch functions
def test_torch_functions_only_in_coordinates_mode():
    lidar = PointGoalEnv(level=1)
    assert not hasattr(lidar, "torch_reward") and not hasattr(lidar, "torch_cost")
    with pytest.raises(AttributeError, match="coordinates"):
        _ = lidar.torch_reward
    coords = gymnasium.make("sb3_cdcem.envs:SafePointGoal1-v0", obs_mode="coordinates")
    assert callable(coords.unwrapped.torch_reward) and callable(coords.get_wrapper_attr("torch_cost"))


@pytest.mark.parametrize("level", [1, 2])
def test_torch_reward_and_cost_agree_with_env_rollout(level: int):
    env = PointGoalEnv(level=level, obs_mode="coordinates")
    obs, _ = env.reset(seed=11)
    rng = np.random.default_rng(1)
    sl = env.obs_slices["goal"]
    observations, actions, rewards, hazard_costs, goals = [obs], [], [], [], 0
    for t in range(1000):
        g = obs[sl]  # steer to the goal most of the time so that goals are reached
        act = np.array([1.0, np.clip(3 * math.atan2(g[1], g[0]), -1, 1)]) if t % 100 < 80 else rng.uniform(-1, 1, 2)
        obs, reward, _, _, info = env.step(act)
        observations.append(obs)
        actions.append(act)
        rewards.append(reward)
        hazard_costs.append(info["cost_hazards"])
        goals += info["goal_met"]
    assert goals >= 2  # respawn steps are covered
    o = torch.tensor(np.array(observations))
    a = torch.tensor(np.array(actions))
    r = env.torch_reward(o[:-1], a, o[1:])
    c = env.torch_cost(o[:-1], a, o[1:])
    np.testing.assert_allclose(r.numpy(), rewards, atol=1e-9)
    np.testing.assert_array_equal(c.numpy(), hazard_costs)
    # any leading batch dims, float32, gradients
    o3 = o[:-1].reshape(10, 100, -1).float().requires_grad_(True)
    n3 = o[1:].reshape(10, 100, -1).float().requires_grad_(True)
    r3 = env.torch_reward(o3, a.reshape(10, 100, 2).float(), n3)
    assert r3.shape == (10, 100) and r3.dtype == torch.float32
    r3.sum().backward()
    assert torch.isfinite(o3.grad).all() and torch.isfinite(n3.grad).all() and n3.grad.abs().sum() > 0
    assert env.torch_cost(o3, a.reshape(10, 100, 2), n3).shape == (10, 100)


def test_torch_cost_hits_hazard_in_coordinates_mode():
    env = PointGoalEnv(level=1, obs_mode="coordinates")
    env.reset(seed=0)
    inside = env.set_layout(robot_xy=env.hazards_pos[0] + [0.1, 0.0], robot_yaw=1.0)
    outside = env.set_layout(robot_xy=env.hazards_pos[0] + [0.25, 0.0], robot_yaw=1.0)
    batch = torch.tensor(np.stack([inside, outside]))
    np.testing.assert_array_equal(env.torch_cost(batch, torch.zeros(2, 2), batch).numpy(), [1.0, 0.0])
    soft = env.torch_cost_smooth(batch, torch.zeros(2, 2), batch, temperature=0.01)
    assert soft[0] > 0.99 and soft[1] < 0.01


# ---------------------------------------------------------------- rendering
def test_render_numpy_top_down_always_works():
    env = PointGoalEnv(level=2, render_mode="rgb_array", render_backend="numpy", width=64, height=48)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) >= 4  # floor, goal, hazards, robot at least
    assert PointGoalEnv(level=0).render() is None  # no render_mode


def test_render_mujoco_without_gl_names_the_fix(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = PointGoalEnv(level=1, render_mode="rgb_array", render_backend="mujoco")
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="MUJOCO_GL=egl"):
        env.render()
    auto = PointGoalEnv(level=1, render_mode="rgb_array", width=32, height=32)
    auto.reset(seed=0)
    assert auto.render().shape == (32, 32, 3) and auto.render_fallback_reason is not None
