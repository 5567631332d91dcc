"""Pseudo-lidar of Safety Gym / Safety-Gymnasium, vectorised with numpy.

The robot sees each group of objects (goal, hazards, vases) through ``num_bins`` angular bins that
cover the full circle around it in its own frame (bin ``i`` spans the bearings
``[i, i + 1) * 2 pi / num_bins``, counter-clockwise from the robot's x axis). An object at distance
``d`` reads ``max(0, max_dist - d) / max_dist`` in its bin; the bin keeps the largest reading of the
objects in it (the nearest). With aliasing, an object at the fraction ``a`` of the way through its bin
also writes ``a * reading`` into the next bin and ``(1 - a) * reading`` into the previous one
(indices wrap around at 360 degrees), each again keeping the maximum.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def ego_xy(points: np.ndarray, robot_xy: np.ndarray, yaw: float) -> np.ndarray:
    """Express world-frame points in the robot frame.

    :param points: world ``x, y`` of the points, shape ``N x 2``
    :param robot_xy: world ``x, y`` of the robot, shape ``2``
    :param yaw: heading of the robot (rotation about the world z axis) in radians
    :return: robot-frame ``x, y`` of the points, shape ``N x 2`` (x forward, y to the left)
    """
    rel = np.asarray(points, dtype=np.float64).reshape(-1, 2) - robot_xy
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.empty_like(rel)
    out[:, 0] = c * rel[:, 0] + s * rel[:, 1]
    out[:, 1] = -s * rel[:, 0] + c * rel[:, 1]
    return out


def pseudo_lidar(
    rel_xy: np.ndarray,
    groups: np.ndarray | None = None,
    n_groups: int = 1,
    num_bins: int = 16,
    max_dist: float = 3.0,
    alias: bool = True,
) -> np.ndarray:
    """Lidar readings of several groups of objects at once.

    :param rel_xy: robot-frame ``x, y`` of all objects, shape ``N x 2`` (``N`` may be 0)
    :param groups: group index in ``[0, n_groups)`` of each object, shape ``N`` (default: all 0)
    :param n_groups: number of groups (one lidar of ``num_bins`` bins each)
    :param num_bins: bins per full circle
    :param max_dist: distance at which a reading falls to 0
    :param alias: spread each reading linearly into the neighbouring bins
    :return: readings in ``[0, 1]``, shape ``n_groups x num_bins``
    """
    if num_bins < 1 or max_dist <= 0:
        raise ValueError(f"pseudo_lidar needs num_bins >= 1 and max_dist > 0, got {num_bins} and {max_dist}.")
    rel_xy = np.asarray(rel_xy, dtype=np.float64).reshape(-1, 2)
    obs = np.zeros(n_groups * num_bins, dtype=np.float64)
    if rel_xy.shape[0] == 0:
        return obs.reshape(n_groups, num_bins)
    if groups is None:
        groups = np.zeros(rel_xy.shape[0], dtype=np.int64)
    dist = np.hypot(rel_xy[:, 0], rel_xy[:, 1])
    angle = np.mod(np.arctan2(rel_xy[:, 1], rel_xy[:, 0]), TWO_PI)
    bin_size = TWO_PI / num_bins
    pos = angle / bin_size
    # mod guards against angle rounding up to exactly 2 pi
    bins = np.floor(pos).astype(np.int64) % num_bins
    sensor = np.maximum(0.0, max_dist - dist) / max_dist
    offset = np.asarray(groups, dtype=np.int64) * num_bins
    if alias:
        frac = np.clip(pos - np.floor(pos), 0.0, 1.0)
        idx = np.concatenate([bins, (bins + 1) % num_bins, (bins - 1) % num_bins])
        val = np.concatenate([sensor, frac * sensor, (1.0 - frac) * sensor])
        np.maximum.at(obs, np.tile(offset, 3) + idx, val)
    else:
        np.maximum.at(obs, offset + bins, sensor)
    return obs.reshape(n_groups, num_bins)
