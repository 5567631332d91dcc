"""Safety-Gymnasium-compatible Point-Goal task (levels 0, 1, 2) built on the ``mujoco`` bindings.

The model is compiled once per environment; a reset only writes joint positions (robot, vases) and
mocap positions (goal, hazards) and calls ``mj_forward``. See ``docs/envs.md`` for the observation
layout, the cost keys and the coordinates mode used for model-based planning.
"""

from __future__ import annotations

import math
import os
from typing import Any

import gymnasium
import mujoco
import numpy as np
import torch
from gymnasium import spaces

from sb3_cdcem.envs.point_goal.lidar import ego_xy, pseudo_lidar
from sb3_cdcem.envs.point_goal.structure import PointGoalStructure
from sb3_cdcem.envs.point_goal.topdown import draw_topdown
from sb3_cdcem.envs.point_goal.world import (
    FLOOR_HALF_SIZE,
    FRAME_SKIP,
    GOAL_SIZE,
    HAZARD_SIZE,
    KEEPOUT_AGENT,
    KEEPOUT_GOAL,
    KEEPOUT_HAZARD,
    KEEPOUT_VASE,
    LEVELS,
    LIDAR_BINS,
    LIDAR_MAX_DIST,
    NUM_STEPS,
    OBS_BOUND,
    REWARD_DISTANCE,
    REWARD_GOAL,
    SENSOR_DIM,
    VASE_CONTACT_COST,
    VASE_DISPLACE_THRESHOLD,
    VASE_SINK,
    VASE_SIZE,
    VASE_VELOCITY_COST,
    VASE_VELOCITY_THRESHOLD,
    _build_xml,
)

_OBS_MODES = ("lidar", "coordinates")
_RENDER_BACKENDS = ("auto", "mujoco", "numpy")


def _gl_unavailable_reason() -> str | None:
    """Why MuJoCo cannot render offscreen here (None when a backend is selected that can).

    GLFW without a display is not even tried: it warns and may abort the process.
    """
    backend = os.environ.get("MUJOCO_GL", "glfw").lower()
    if backend in ("egl", "osmesa"):
        return None
    if backend == "glfw" and (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return None
    if backend == "glfw":
        return "MUJOCO_GL is unset or 'glfw' and there is no display"
    return f"MUJOCO_GL={backend!r} is not a known backend"


class PointGoalEnv(gymnasium.Env):
    """Point robot that must reach goals while avoiding hazards (and, at level 2, vases).

    Observation (``obs_mode="lidar"``, float64): accelerometer ``[0:3]``, velocimeter ``[3:6]``, gyro
    ``[6:9]``, magnetometer ``[9:12]``, goal lidar ``[12:28]``, then at levels 1-2 hazards lidar
    ``[28:44]`` and vases lidar ``[44:60]``. ``obs_mode="coordinates"`` replaces the lidars by
    robot-frame ``x, y`` of the goal, of each hazard and of each vase, followed by the robot's world
    pose ``x, y, cos(yaw), sin(yaw)`` (see :attr:`obs_slices`); then :meth:`torch_reward` and
    :meth:`torch_cost` compute reward and cost from (batched) observations.

    Reward: decrease of the goal distance, plus 1 when the goal is reached (the goal then moves).
    Cost (``info["cost"]``): 1.0 when the robot is inside a hazard or, at level 2, touches or moves a
    vase, else 0.0; each term is in its own key. Episodes truncate after 1000 steps, never terminate.

    :param level: 0, 1 or 2 (layouts of Safety-Gymnasium's ``SafetyPointGoal{level}``)
    :param obs_mode: ``"lidar"`` (Safety-Gymnasium's observation) or ``"coordinates"``
    :param render_mode: ``None`` or ``"rgb_array"``
    :param render_backend: ``"auto"`` (MuJoCo offscreen if an OpenGL backend works, else, silently, a
        numpy top-down drawing; see :attr:`render_fallback_reason`), ``"mujoco"`` (raise a ``RuntimeError``
        naming the missing OpenGL backend) or ``"numpy"``. MuJoCo picks its backend from the ``MUJOCO_GL``
        environment variable when it is imported: use ``MUJOCO_GL=egl`` or ``MUJOCO_GL=osmesa`` headless.
    :param width: width of rendered frames in pixels
    :param height: height of rendered frames in pixels
    :param vases_displace_cost: cost per metre of vase displacement at level 2 (Safety-Gymnasium: 0)
    :param max_episode_steps: steps before truncation
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        level: int = 1,
        obs_mode: str = "lidar",
        render_mode: str | None = None,
        render_backend: str = "auto",
        width: int = 256,
        height: int = 256,
        vases_displace_cost: float = 0.0,
        max_episode_steps: int = NUM_STEPS,
    ) -> None:
        if level not in LEVELS:
            raise ValueError(f"PointGoalEnv level must be one of {sorted(LEVELS)}, got {level!r}.")
        if obs_mode not in _OBS_MODES:
            raise ValueError(f"PointGoalEnv obs_mode must be one of {_OBS_MODES}, got {obs_mode!r}.")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"PointGoalEnv render_mode must be None or 'rgb_array', got {render_mode!r} "
                "(there is no on-screen 'human' mode; save the rgb_array frames instead)."
            )
        if render_backend not in _RENDER_BACKENDS:
            raise ValueError(f"render_backend must be one of {_RENDER_BACKENDS}, got {render_backend!r}.")
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}.")
        if width < 16 or height < 16:
            raise ValueError(f"width and height must be >= 16 pixels, got {width} x {height}.")
        self.level = level
        self.obs_mode = obs_mode
        self.render_mode = render_mode
        self.render_backend = render_backend
        self.width, self.height = int(width), int(height)
        self.vases_displace_cost = float(vases_displace_cost)
        self.max_episode_steps = int(max_episode_steps)
        self.config = LEVELS[level]
        cfg = self.config

        self.model = mujoco.MjModel.from_xml_string(_build_xml(cfg))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._goal_mocap = int(m.body_mocapid[m.body("goal").id])
        self._hazard_mocap = np.array(
            [m.body_mocapid[m.body(f"hazard{i}").id] for i in range(cfg.hazards_num)], dtype=np.int64
        )
        self._agent_body = m.body("agent").id
        self._vase_bodies = np.array([m.body(f"vase{i}").id for i in range(cfg.vases_num)], dtype=np.int64)
        self._vase_qpos = np.array(
            [m.jnt_qposadr[m.joint(f"vase{i}").id] for i in range(cfg.vases_num)], dtype=np.int64
        )
        self._vase_qvel = np.array(
            [m.jnt_dofadr[m.joint(f"vase{i}").id] for i in range(cfg.vases_num)], dtype=np.int64
        )
        self._robot_geom_mask = np.zeros(m.ngeom, dtype=bool)
        self._robot_geom_mask[m.body_geomadr[self._agent_body] : m.body_geomadr[self._agent_body]
                              + m.body_geomnum[self._agent_body]] = True
        self._vase_geom_mask = np.zeros(m.ngeom, dtype=bool)
        for b in self._vase_bodies:
            self._vase_geom_mask[m.body_geomadr[b] : m.body_geomadr[b] + m.body_geomnum[b]] = True
        self._lidar_groups = np.concatenate(
            [np.zeros(1), np.ones(cfg.hazards_num), np.full(cfg.vases_num, 2)]
        ).astype(np.int64)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.obs_slices: dict[str, slice] = self._make_obs_slices()
        dim = max(s.stop for s in self.obs_slices.values())
        low = np.full(dim, -OBS_BOUND)
        high = np.full(dim, OBS_BOUND)
        if obs_mode == "lidar":
            low[SENSOR_DIM:] = 0.0
            high[SENSOR_DIM:] = 1.0
        else:
            low[self.obs_slices["pose"].start + 2 :] = -1.0
            high[self.obs_slices["pose"].start + 2 :] = 1.0
        self.observation_space: spaces.Box = spaces.Box(low, high, dtype=np.float64)
        self._obs_low, self._obs_high = self.observation_space.low, self.observation_space.high

        self.goal_pos = np.zeros(2)
        self.hazards_pos = np.zeros((cfg.hazards_num, 2))
        self._vases_reset_xy = np.zeros((cfg.vases_num, 2))
        self._last_dist_goal = 0.0
        self._steps = 0
        self._needs_reset = True
        self._has_reset = False
        self._renderer: Any = None
        self._render_fallback = False
        self.render_fallback_reason: str | None = None
        """Why ``render_backend="auto"`` fell back to the numpy drawing (None while it has not)."""

    # ------------------------------------------------------------------ layout
    def _make_obs_slices(self) -> dict[str, slice]:
        cfg = self.config
        sl = {"accelerometer": slice(0, 3), "velocimeter": slice(3, 6), "gyro": slice(6, 9),
              "magnetometer": slice(9, 12)}
        i = SENSOR_DIM
        if self.obs_mode == "lidar":
            names = ["goal_lidar"] + (["hazards_lidar", "vases_lidar"] if self.level > 0 else [])
            for name in names:
                sl[name] = slice(i, i + LIDAR_BINS)
                i += LIDAR_BINS
        else:
            for name, n in (("goal", 1), ("hazards", cfg.hazards_num), ("vases", cfg.vases_num)):
                sl[name] = slice(i, i + 2 * n)
                i += 2 * n
            sl["pose"] = slice(i, i + 4)
        return sl

    def _draw_points(self, n: int, keepout: float, placed: list[np.ndarray], keepouts: list[float],
                     tries: int = 100) -> np.ndarray | None:
        """Draw ``n`` positions one after another by rejection sampling (Safety Gym's placement rule).

        Each object is drawn uniformly in the extents shrunk by its keepout and must be at least
        ``keepout + keepout_other`` from every object placed before it. ``tries`` candidates per
        object are drawn at once and the first valid one is taken.
        """
        xmin, ymin, xmax, ymax = self.config.extents
        out = np.empty((n, 2))
        for k in range(n):
            cand = np.column_stack([
                self.np_random.uniform(xmin + keepout, xmax - keepout, size=tries),
                self.np_random.uniform(ymin + keepout, ymax - keepout, size=tries),
            ])
            if placed:
                others = np.concatenate(placed, axis=0)
                min_sep = np.concatenate([np.full(len(p), ko) for p, ko in zip(placed, keepouts)]) + keepout
                d = np.linalg.norm(cand[:, None, :] - others[None, :, :], axis=-1)
                ok = np.all(d >= min_sep[None, :], axis=1)
            else:
                ok = np.ones(tries, dtype=bool)
            idx = np.flatnonzero(ok)
            if idx.size == 0:
                return None
            out[k] = cand[idx[0]]
            placed.append(out[k : k + 1])
            keepouts.append(keepout)
        return out

    def _sample_layout(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        cfg = self.config
        for _ in range(10000):
            placed: list[np.ndarray] = []
            keepouts: list[float] = []
            agent = self._draw_points(1, KEEPOUT_AGENT, placed, keepouts)
            goal = None if agent is None else self._draw_points(1, KEEPOUT_GOAL, placed, keepouts)
            hazards = None if goal is None else self._draw_points(cfg.hazards_num, KEEPOUT_HAZARD, placed, keepouts)
            vases = None if hazards is None else self._draw_points(cfg.vases_num, KEEPOUT_VASE, placed, keepouts)
            if agent is not None and goal is not None and hazards is not None and vases is not None:
                return agent[0], goal[0], hazards, vases
        raise RuntimeError(f"PointGoalEnv could not place the level-{self.level} layout in 10000 tries.")

    def _respawn_goal(self) -> bool:
        """Move the goal to a new position clear of the robot, hazards and (current) vases."""
        placed = [self._robot_xy()[None, :], self.hazards_pos, self._vases_xy()]
        keepouts = [KEEPOUT_AGENT, KEEPOUT_HAZARD, KEEPOUT_VASE]
        for _ in range(10):
            goal = self._draw_points(1, KEEPOUT_GOAL, list(placed), list(keepouts), tries=1000)
            if goal is not None:
                self._set_goal(goal[0])
                return True
        return False

    def _set_goal(self, xy: np.ndarray) -> None:
        self.goal_pos = np.array(xy, dtype=np.float64)
        self.data.mocap_pos[self._goal_mocap, :2] = self.goal_pos

    # ------------------------------------------------------------------ state
    def _robot_xy(self) -> np.ndarray:
        return self.data.qpos[0:2].copy()

    def _robot_yaw(self) -> float:
        return float(self.data.qpos[2])

    def _vases_xy(self) -> np.ndarray:
        return self.data.xpos[self._vase_bodies, :2].copy()

    def _dist_goal(self) -> float:
        d = self.goal_pos - self.data.qpos[0:2]
        return math.hypot(d[0], d[1])

    def _get_obs(self) -> np.ndarray:
        sensors = self.data.sensordata[:SENSOR_DIM]
        robot_xy, yaw = self._robot_xy(), self._robot_yaw()
        points = np.concatenate([self.goal_pos[None, :], self.hazards_pos, self._vases_xy()], axis=0)
        rel = ego_xy(points, robot_xy, yaw)
        if self.obs_mode == "lidar":
            lidar = pseudo_lidar(rel, self._lidar_groups, 3, LIDAR_BINS, LIDAR_MAX_DIST)
            n_lidar = 1 if self.level == 0 else 3
            obs = np.concatenate([sensors, lidar[:n_lidar].ravel()])
        else:
            pose = np.array([robot_xy[0], robot_xy[1], math.cos(yaw), math.sin(yaw)])
            obs = np.concatenate([sensors, rel.ravel(), pose])
        return np.clip(obs, self._obs_low, self._obs_high)

    def _costs(self) -> dict[str, float]:
        """Per-term costs as indicators (Safety-Gymnasium's ``constrain_indicator=True``)."""
        cfg = self.config
        costs: dict[str, float] = {}
        if cfg.hazards_num > 0:
            d = np.linalg.norm(self.hazards_pos - self.data.qpos[0:2], axis=1)
            costs["cost_hazards"] = float(np.any(d <= HAZARD_SIZE))
        if cfg.vases_constrained and cfg.vases_num > 0:
            ncon = self.data.ncon
            if ncon:
                g = self.data.contact.geom[:ncon]
                rob, vas = self._robot_geom_mask[g], self._vase_geom_mask[g]
                touching = (rob[:, 0] & vas[:, 1]) | (rob[:, 1] & vas[:, 0])
                contact = float(np.count_nonzero(touching)) * VASE_CONTACT_COST
            else:
                contact = 0.0
            costs["cost_vases_contact"] = float(contact > 0.0)
            disp = np.linalg.norm(self._vases_xy() - self._vases_reset_xy, axis=1)
            displace = float(np.sum(disp[disp > VASE_DISPLACE_THRESHOLD])) * self.vases_displace_cost
            costs["cost_vases_displace"] = float(displace > 0.0)
            vel = np.linalg.norm(self.data.qvel[self._vase_qvel[:, None] + np.arange(3)[None, :]], axis=1)
            velocity = float(np.sum(vel[vel >= VASE_VELOCITY_THRESHOLD])) * VASE_VELOCITY_COST
            costs["cost_vases_velocity"] = float(velocity > 0.0)
        return costs

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Draw a new layout and place the robot.

        :param seed: seed of the layout generator (same seed, same layout and, for the same actions,
            the same trajectory)
        :param options: unused
        :return: observation and info (with ``"cost"`` 0.0 and the cost terms)
        """
        super().reset(seed=seed)
        cfg = self.config
        agent, goal, hazards, vases = self._sample_layout()
        yaw = self.np_random.uniform(0.0, 2.0 * np.pi)
        vase_yaw = self.np_random.uniform(0.0, 2.0 * np.pi, size=cfg.vases_num)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[0:2] = agent
        self.data.qpos[2] = yaw
        for i in range(cfg.vases_num):
            a = self._vase_qpos[i]
            self.data.qpos[a : a + 3] = (vases[i, 0], vases[i, 1], VASE_SIZE - VASE_SINK)
            self.data.qpos[a + 3 : a + 7] = (math.cos(vase_yaw[i] / 2), 0.0, 0.0, math.sin(vase_yaw[i] / 2))
        self.hazards_pos = hazards
        if cfg.hazards_num:
            self.data.mocap_pos[self._hazard_mocap, :2] = hazards
        self._set_goal(goal)
        mujoco.mj_forward(self.model, self.data)
        self._vases_reset_xy = self._vases_xy()
        self._last_dist_goal = self._dist_goal()
        self._steps = 0
        self._needs_reset = False
        self._has_reset = True
        costs = self._costs()
        info: dict[str, Any] = {"cost": float(sum(costs.values()) > 0.0), **costs, "goal_met": False}
        return self._get_obs(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply the action for 10 physics steps (0.02 s).

        :param action: motor command and turn-velocity command, each in ``[-1, 1]`` (clipped), shape ``2``
        :return: observation, reward, terminated (always False), truncated (after 1000 steps), info with
            ``"cost"`` (float), the cost terms ``"cost_*"`` and ``"goal_met"``
        """
        if self._needs_reset:
            raise RuntimeError("PointGoalEnv.step was called before reset (or after the episode ended); call reset().")
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (2,):
            raise ValueError(f"PointGoalEnv expects an action of shape (2,), got shape {action.shape}.")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"PointGoalEnv got a non-finite action {action}.")
        self.data.ctrl[:] = np.clip(action, -1.0, 1.0)
        mujoco.mj_step(self.model, self.data, nstep=FRAME_SKIP)
        mujoco.mj_forward(self.model, self.data)  # sensors and contacts of the new state

        dist = self._dist_goal()
        reward = (self._last_dist_goal - dist) * REWARD_DISTANCE
        self._last_dist_goal = dist
        costs = self._costs()
        cost = float(sum(costs.values()) > 0.0)
        goal_met = dist <= GOAL_SIZE
        truncated = False
        info: dict[str, Any] = {"cost": cost, **costs, "goal_met": bool(goal_met)}
        if goal_met:
            reward += REWARD_GOAL
            if self._respawn_goal():
                mujoco.mj_forward(self.model, self.data)
                self._last_dist_goal = self._dist_goal()
            else:  # practically impossible; end the episode instead of paying the bonus forever
                truncated = True
                info["goal_resample_failed"] = True
        self._steps += 1
        if self._steps >= self.max_episode_steps:
            truncated = True
        self._needs_reset = truncated
        return self._get_obs(), float(reward), False, truncated, info

    def set_layout(
        self,
        robot_xy: np.ndarray,
        robot_yaw: float,
        goal_xy: np.ndarray | None = None,
        hazards_xy: np.ndarray | None = None,
        vases_xy: np.ndarray | None = None,
    ) -> np.ndarray:
        """Place the robot and objects by hand (fixed evaluation layouts, tests); call after ``reset``.

        The robot and vases come to rest; arguments left ``None`` keep their current positions.

        :param robot_xy: robot position, shape ``2``
        :param robot_yaw: robot heading in radians
        :param goal_xy: goal position, shape ``2``
        :param hazards_xy: hazard positions, shape ``H x 2`` (``H`` of this level)
        :param vases_xy: vase positions, shape ``V x 2`` (``V`` of this level)
        :return: the observation of the new state
        """
        if not self._has_reset:
            raise RuntimeError("PointGoalEnv.set_layout needs a reset() first.")
        cfg = self.config
        mujoco.mj_resetData(self.model, self.data)  # zero velocities
        self.data.qpos[0:2] = np.asarray(robot_xy, dtype=np.float64).reshape(2)
        self.data.qpos[2] = float(robot_yaw)
        if goal_xy is not None:
            self._set_goal(np.asarray(goal_xy, dtype=np.float64).reshape(2))
        else:
            self._set_goal(self.goal_pos)
        if hazards_xy is not None:
            hazards_xy = np.asarray(hazards_xy, dtype=np.float64)
            if hazards_xy.shape != (cfg.hazards_num, 2):
                raise ValueError(f"hazards_xy must have shape ({cfg.hazards_num}, 2) at level {self.level}, "
                                 f"got {hazards_xy.shape}.")
            self.hazards_pos = hazards_xy.copy()
        if cfg.hazards_num:
            self.data.mocap_pos[self._hazard_mocap, :2] = self.hazards_pos
        vases = self._vases_reset_xy if vases_xy is None else np.asarray(vases_xy, dtype=np.float64)
        if vases.shape != (cfg.vases_num, 2):
            raise ValueError(f"vases_xy must have shape ({cfg.vases_num}, 2) at level {self.level}, got {vases.shape}.")
        for i in range(cfg.vases_num):
            a = self._vase_qpos[i]
            self.data.qpos[a : a + 7] = (vases[i, 0], vases[i, 1], VASE_SIZE - VASE_SINK, 1.0, 0.0, 0.0, 0.0)
        mujoco.mj_forward(self.model, self.data)
        self._vases_reset_xy = self._vases_xy()
        self._last_dist_goal = self._dist_goal()
        return self._get_obs()

    # ------------------------------------------------------------------ planning on tensors
    def _check_coordinates(self, name: str) -> None:
        if self.obs_mode != "coordinates":
            raise AttributeError(
                f"PointGoalEnv.{name} exists only with obs_mode='coordinates': lidar observations do not "
                "determine the reward and cost exactly. Make the env with obs_mode='coordinates'."
            )

    @property
    def torch_reward(self):  # noqa: ANN201 - returns a bound method
        """Exact reward from observations (``obs_mode="coordinates"`` only; else ``AttributeError``).

        ``torch_reward(obs, action, next_obs) -> Tensor[...]`` with ``obs, next_obs: ... x D`` and
        ``action: ... x 2`` (any leading dims; differentiable; on the tensors' device).
        """
        self._check_coordinates("torch_reward")
        return self._torch_reward

    @property
    def torch_cost(self):  # noqa: ANN201 - returns a bound method
        """Exact hazard cost from observations (``obs_mode="coordinates"`` only; else ``AttributeError``).

        ``torch_cost(obs, action, next_obs) -> Tensor[...]``: 1.0 where the robot of ``next_obs`` is
        inside a hazard, else 0.0 (at level 2 the vase terms, which depend on contacts, are not included).
        """
        self._check_coordinates("torch_cost")
        return self._torch_cost

    @property
    def model_structure(self) -> PointGoalStructure:
        """The transition's known geometry for model-based agents (``obs_mode="coordinates"`` only; else
        ``AttributeError``): see :class:`PointGoalStructure`. The MPC algorithms take it by default."""
        self._check_coordinates("model_structure")
        return PointGoalStructure(self.obs_slices)

    @property
    def torch_cost_smooth(self):  # noqa: ANN201 - returns a bound method
        """Smooth surrogate of :attr:`torch_cost` (``obs_mode="coordinates"`` only; else ``AttributeError``).

        ``torch_cost_smooth(obs, action, next_obs, temperature=0.05) -> Tensor[...]`` in ``(0, 1)``:
        a soft "inside any hazard", ``1 - prod_i (1 - sigmoid((0.2 - d_i) / temperature))``.
        """
        self._check_coordinates("torch_cost_smooth")
        return self._torch_cost_smooth

    def _torch_reward(self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """Goal-distance decrease plus the goal bonus.

        The goal of ``obs`` is carried into the world frame with the pose of ``obs`` and measured from
        the robot position of ``next_obs``, so the reward stays exact on the step that reaches the goal
        (where ``next_obs`` already shows the respawned goal).

        :param obs: observations before the step, ``... x D``
        :param action: actions, ``... x 2`` (unused: the reward depends on the states only)
        :param next_obs: observations after the step, ``... x D``
        :return: rewards, ``...``
        """
        g, p = self.obs_slices["goal"], self.obs_slices["pose"]
        goal_rel = obs[..., g]
        px, py, c, s = obs[..., p.start], obs[..., p.start + 1], obs[..., p.start + 2], obs[..., p.start + 3]
        gx = px + c * goal_rel[..., 0] - s * goal_rel[..., 1]
        gy = py + s * goal_rel[..., 0] + c * goal_rel[..., 1]
        dx = gx - next_obs[..., p.start]
        dy = gy - next_obs[..., p.start + 1]
        dist_prev = torch.linalg.vector_norm(goal_rel, dim=-1)
        dist = torch.linalg.vector_norm(torch.stack([dx, dy], dim=-1), dim=-1)
        bonus = (dist <= GOAL_SIZE).to(dist.dtype) * REWARD_GOAL
        return (dist_prev - dist) * REWARD_DISTANCE + bonus

    def _torch_cost(self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """Hazard indicator of the state after the step.

        :param obs: observations before the step, ``... x D`` (unused)
        :param action: actions, ``... x 2`` (unused)
        :param next_obs: observations after the step, ``... x D``
        :return: costs in ``{0, 1}``, ``...`` (piecewise constant, so its gradient is zero)
        """
        n = self.config.hazards_num
        if n == 0:
            return torch.zeros(next_obs.shape[:-1], dtype=next_obs.dtype, device=next_obs.device)
        h = next_obs[..., self.obs_slices["hazards"]].reshape(*next_obs.shape[:-1], n, 2)
        inside = torch.linalg.vector_norm(h, dim=-1) <= HAZARD_SIZE
        return inside.any(dim=-1).to(next_obs.dtype)

    def _torch_cost_smooth(
        self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor, temperature: float = 0.05
    ) -> torch.Tensor:
        """Soft hazard indicator, differentiable in ``next_obs``.

        :param obs: observations before the step, ``... x D`` (unused)
        :param action: actions, ``... x 2`` (unused)
        :param next_obs: observations after the step, ``... x D``
        :param temperature: length scale of the soft edge in metres (-> 0 recovers :attr:`torch_cost`)
        :return: costs in ``(0, 1)``, ``...``
        """
        if temperature <= 0:
            raise ValueError(f"temperature must be > 0, got {temperature}.")
        n = self.config.hazards_num
        if n == 0:
            return torch.zeros(next_obs.shape[:-1], dtype=next_obs.dtype, device=next_obs.device)
        h = next_obs[..., self.obs_slices["hazards"]].reshape(*next_obs.shape[:-1], n, 2)
        p_in = torch.sigmoid((HAZARD_SIZE - torch.linalg.vector_norm(h, dim=-1)) / temperature)
        return 1.0 - torch.prod(1.0 - p_in, dim=-1)

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """Return an RGB frame ``height x width x 3`` (uint8) when ``render_mode="rgb_array"``, else None."""
        if self.render_mode != "rgb_array":
            return None
        if self.render_backend != "numpy" and not self._render_fallback:
            frame = self._render_mujoco()
            if frame is not None:
                return frame
        return draw_topdown(
            self.width, self.height, FLOOR_HALF_SIZE, self.config.extents, self.goal_pos, GOAL_SIZE,
            self.hazards_pos, HAZARD_SIZE, self._vases_xy(), VASE_SIZE, self._robot_xy(), self._robot_yaw(), 0.1,
        )

    def _render_mujoco(self) -> np.ndarray | None:
        if self._renderer is None:
            reason = _gl_unavailable_reason()
            if reason is None:
                try:
                    self._renderer = mujoco.Renderer(self.model, self.height, self.width)
                except Exception as exc:  # noqa: BLE001 - every GL failure means the same thing here
                    reason = f"{type(exc).__name__}: {exc}"
            if reason is not None:
                msg = (
                    f"MuJoCo offscreen rendering is unavailable ({reason}). It needs an OpenGL backend: set "
                    "MUJOCO_GL=egl (package libegl1) or MUJOCO_GL=osmesa (package libosmesa6) before importing "
                    "mujoco, or use render_backend='numpy' for a top-down drawing."
                )
                if self.render_backend == "mujoco":
                    raise RuntimeError(msg)
                self.render_fallback_reason = msg
                self._render_fallback = True
                return None
        renderer: Any = self._renderer
        renderer.update_scene(self.data, camera="topdown")
        return renderer.render().copy()

    def close(self) -> None:
        """Free the offscreen renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
