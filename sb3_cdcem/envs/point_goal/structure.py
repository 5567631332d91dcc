"""The known structure of a Point-Goal transition, for the MPC agents' dynamics ensemble."""

from __future__ import annotations

import torch

from sb3_cdcem.common.models.structure import ModelStructure


class PointGoalStructure(ModelStructure):
    """The known geometry of a Point-Goal transition in ``obs_mode="coordinates"``.

    The robot's motion depends on its own sensors and the action, not on where the goal or the hazards are;
    everything else follows from the motion by rotation. So the ensemble learns, from the accelerometer,
    velocimeter and gyro (9 features) and the action, 12 targets: the change of those 9 readings, the
    robot-frame displacement ``d`` (2) and the yaw change ``dpsi``. The next observation is then exact:

    * every robot-frame point (goal, hazards, vases): ``p' = R(-dpsi) (p - d)``;
    * the magnetometer (a world-fixed field seen in the robot frame): ``m'_xy = R(-dpsi) m_xy``;
    * the pose: ``xy' = xy + R(psi) d`` and ``(cos, sin)(psi + dpsi)``.

    Exact up to the goal's respawn on reaching it and vases that the robot pushes (level 2). With 1,000
    random agent steps the 3 x 64 ensemble predicts the goal vector's change with a relative MSE of
    0.012 (0.983 correlation of the goal-distance change), against 0.847 (0.289) for the plain state-delta
    ensemble (``benchmarks/point_goal_model_check.py``).

    :param obs_slices: the env's :attr:`PointGoalEnv.obs_slices` (coordinates mode)
    """

    _SENSORS = ("accelerometer", "velocimeter", "gyro")

    def __init__(self, obs_slices: dict[str, slice]) -> None:
        if "pose" not in obs_slices:
            raise ValueError("PointGoalStructure needs the slices of obs_mode='coordinates' (a 'pose' entry).")
        self.slices = dict(obs_slices)
        self.feature_dim = sum(self.slices[k].stop - self.slices[k].start for k in self._SENSORS)
        self.target_dim = self.feature_dim + 3
        self._points = [k for k in ("goal", "hazards", "vases") if k in self.slices]

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.cat([obs[..., self.slices[k]] for k in self._SENSORS], dim=-1)

    def targets(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        pose, nxt = obs[..., self.slices["pose"]], next_obs[..., self.slices["pose"]]
        c, s = pose[..., 2], pose[..., 3]
        dx, dy = nxt[..., 0] - pose[..., 0], nxt[..., 1] - pose[..., 1]
        d = torch.stack([c * dx + s * dy, -s * dx + c * dy], dim=-1)  # R(-psi) (xy' - xy)
        dpsi = torch.atan2(nxt[..., 3] * c - nxt[..., 2] * s, nxt[..., 2] * c + nxt[..., 3] * s)
        return torch.cat([self.features(next_obs) - self.features(obs), d, dpsi.unsqueeze(-1)], dim=-1)

    def next_obs(self, obs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        f = self.feature_dim
        sensors = self.features(obs) + targets[..., :f]
        d, dpsi = targets[..., f : f + 2], targets[..., f + 2]
        cd, sd = torch.cos(dpsi).unsqueeze(-1), torch.sin(dpsi).unsqueeze(-1)

        def rotate_back(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:  # R(-dpsi) [x, y], ... x K x 2
            return torch.stack([cd * x + sd * y, -sd * x + cd * y], dim=-1)

        sizes = [self.slices[k].stop - self.slices[k].start for k in self._SENSORS]
        parts: dict[str, torch.Tensor] = dict(zip(self._SENSORS, sensors.split(sizes, dim=-1)))
        mag = obs[..., self.slices["magnetometer"]]
        parts["magnetometer"] = torch.cat([rotate_back(mag[..., 0:1], mag[..., 1:2]).flatten(-2), mag[..., 2:]], -1)
        for k in self._points:
            pts = obs[..., self.slices[k]].unflatten(-1, (-1, 2))  # ... x K x 2
            rel = pts - d.unsqueeze(-2)
            parts[k] = rotate_back(rel[..., 0], rel[..., 1]).flatten(-2)
        pose = obs[..., self.slices["pose"]]
        c, s = pose[..., 2:3], pose[..., 3:4]
        xy = pose[..., :2] + torch.cat([c * d[..., :1] - s * d[..., 1:], s * d[..., :1] + c * d[..., 1:]], dim=-1)
        parts["pose"] = torch.cat([xy, c * cd - s * sd, s * cd + c * sd], dim=-1)
        order = sorted(parts, key=lambda k: self.slices[k].start)
        return torch.cat([parts[k] for k in order], dim=-1)
