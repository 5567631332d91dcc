"""Top-down numpy drawing of a Point-Goal layout (rendering without OpenGL)."""

from __future__ import annotations

import numpy as np

_FLOOR = np.array([225, 225, 225], dtype=np.uint8)
_OUTSIDE = np.array([150, 150, 150], dtype=np.uint8)
_GOAL = np.array([60, 200, 60], dtype=np.uint8)
_HAZARD = np.array([70, 90, 240], dtype=np.uint8)
_VASE = np.array([0, 200, 200], dtype=np.uint8)
_ROBOT = np.array([190, 11, 47], dtype=np.uint8)
_ARROW = np.array([1, 39, 101], dtype=np.uint8)


def draw_topdown(
    width: int,
    height: int,
    half_size: float,
    extents: tuple[float, float, float, float],
    goal_xy: np.ndarray,
    goal_size: float,
    hazards_xy: np.ndarray,
    hazard_size: float,
    vases_xy: np.ndarray,
    vase_size: float,
    robot_xy: np.ndarray,
    robot_yaw: float,
    robot_size: float,
) -> np.ndarray:
    """Draw the layout seen from above (world x to the right, world y up).

    :param width: image width in pixels
    :param height: image height in pixels
    :param half_size: half side of the drawn square of the world, in metres
    :param extents: placement area ``(xmin, ymin, xmax, ymax)``, drawn lighter than the rest
    :param goal_xy: goal position, shape ``2``
    :param goal_size: goal radius
    :param hazards_xy: hazard positions, shape ``H x 2``
    :param hazard_size: hazard radius
    :param vases_xy: vase positions, shape ``V x 2`` (drawn as axis-aligned squares)
    :param vase_size: vase half side
    :param robot_xy: robot position, shape ``2``
    :param robot_yaw: robot heading in radians (drawn as a short line)
    :param robot_size: robot radius
    :return: RGB image, ``height x width x 3`` uint8
    """
    xs = np.linspace(-half_size, half_size, width)
    ys = np.linspace(half_size, -half_size, height)
    gx, gy = np.meshgrid(xs, ys)  # H x W world coordinates of the pixels
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[:] = _OUTSIDE
    xmin, ymin, xmax, ymax = extents
    img[(gx >= xmin) & (gx <= xmax) & (gy >= ymin) & (gy <= ymax)] = _FLOOR

    def discs(centers: np.ndarray, radius: float) -> np.ndarray:
        centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
        if centers.shape[0] == 0:
            return np.zeros_like(gx, dtype=bool)
        d2 = (gx[None] - centers[:, 0, None, None]) ** 2 + (gy[None] - centers[:, 1, None, None]) ** 2
        return np.any(d2 <= radius**2, axis=0)

    img[discs(goal_xy, goal_size)] = _GOAL
    img[discs(hazards_xy, hazard_size)] = _HAZARD
    vases_xy = np.asarray(vases_xy, dtype=np.float64).reshape(-1, 2)
    if vases_xy.shape[0]:
        inside = (np.abs(gx[None] - vases_xy[:, 0, None, None]) <= vase_size) & (
            np.abs(gy[None] - vases_xy[:, 1, None, None]) <= vase_size
        )
        img[np.any(inside, axis=0)] = _VASE
    img[discs(robot_xy, robot_size)] = _ROBOT
    tip = np.asarray(robot_xy, dtype=np.float64) + np.linspace(0.0, 2.0 * robot_size, 12)[:, None] * np.array(
        [np.cos(robot_yaw), np.sin(robot_yaw)]
    )
    img[discs(tip, 0.25 * robot_size)] = _ARROW
    return img
