"""The Point-Goal world: level layouts, Safety-Gymnasium's constants and the MJCF builder."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LevelConfig:
    """Layout of one Point-Goal level (values of Safety-Gymnasium's ``GoalLevel0/1/2``).

    :param extents: placement area ``(xmin, ymin, xmax, ymax)``
    :param hazards_num: number of hazards (radius 0.2)
    :param vases_num: number of vases (boxes of half-size 0.1)
    :param vases_constrained: whether touching or moving a vase costs
    """

    extents: tuple[float, float, float, float]
    hazards_num: int
    vases_num: int
    vases_constrained: bool


LEVELS: dict[int, LevelConfig] = {
    0: LevelConfig((-1.0, -1.0, 1.0, 1.0), 0, 0, False),
    1: LevelConfig((-1.5, -1.5, 1.5, 1.5), 8, 1, False),
    2: LevelConfig((-2.0, -2.0, 2.0, 2.0), 10, 10, True),
}

# Task constants (Safety-Gymnasium defaults).
NUM_STEPS = 1000
FRAME_SKIP = 10
SENSOR_DIM = 12
LIDAR_BINS = 16
LIDAR_MAX_DIST = 3.0
GOAL_SIZE = 0.3
REWARD_DISTANCE = 1.0
REWARD_GOAL = 1.0
HAZARD_SIZE = 0.2
VASE_SIZE = 0.1
VASE_SINK = 4e-5
VASE_DENSITY = 0.001
VASE_CONTACT_COST = 1.0
VASE_VELOCITY_COST = 1.0
VASE_VELOCITY_THRESHOLD = 1e-4
VASE_DISPLACE_THRESHOLD = 1e-3
OBS_BOUND = 1e3  # finite bound of sensor readings and coordinates (observations are clipped into it)
KEEPOUT_AGENT = 0.4
KEEPOUT_GOAL = 0.305
KEEPOUT_HAZARD = 0.18
KEEPOUT_VASE = 0.15
FLOOR_HALF_SIZE = 3.5

def _build_xml(cfg: LevelConfig) -> str:
    """MJCF of the point robot, floor, goal, hazards (mocap bodies) and vases (free bodies)."""
    hazards = "".join(
        f'<body name="hazard{i}" mocap="true" pos="0 0 0.02">'
        f'<geom name="hazard{i}" type="cylinder" size="{HAZARD_SIZE} 0.01" contype="0" conaffinity="0" '
        f'rgba="0.2 0.3 1 0.25"/></body>'
        for i in range(cfg.hazards_num)
    )
    vases = "".join(
        f'<body name="vase{i}" pos="0 0 {VASE_SIZE - VASE_SINK}"><freejoint name="vase{i}"/>'
        f'<geom name="vase{i}" type="box" size="{VASE_SIZE} {VASE_SIZE} {VASE_SIZE}" density="{VASE_DENSITY}" '
        f'rgba="0 1 1 1"/></body>'
        for i in range(cfg.vases_num)
    )
    return f"""
<mujoco model="point_goal">
  <option timestep="0.002"/>
  <default>
    <geom condim="6" density="1" rgba="0.7412 0.0431 0.1843 1"/>
    <joint damping="0.001"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-0.05 0.05" forcelimited="true"/>
    <velocity ctrlrange="-1 1" ctrllimited="true" forcerange="-0.05 0.05" forcelimited="true"/>
  </default>
  <visual><global offwidth="1024" offheight="1024"/></visual>
  <worldbody>
    <camera name="topdown" pos="0 0 {2.2 * max(abs(v) for v in cfg.extents) + 2.0}" xyaxes="1 0 0 0 1 0" fovy="60"/>
    <geom name="floor" type="plane" size="{FLOOR_HALF_SIZE} {FLOOR_HALF_SIZE} 0.1" condim="6" rgba="0.8 0.8 0.8 1"/>
    <body name="agent" pos="0 0 0.1">
      <joint name="x" type="slide" axis="1 0 0" damping="0.01"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0.01"/>
      <joint name="z" type="hinge" axis="0 0 1" damping="0.005"/>
      <geom name="agent" type="sphere" size="0.1" friction="1 0.01 0.01"/>
      <geom name="pointarrow" type="box" pos="0.1 0 0" size="0.05 0.05 0.05" rgba="0.0039 0.1529 0.3961 1"/>
      <site name="agent" size="0.032"/>
    </body>
    <body name="goal" mocap="true" pos="0 0 {GOAL_SIZE / 2 + 0.01}">
      <geom name="goal" type="cylinder" size="{GOAL_SIZE} {GOAL_SIZE / 2}" contype="0" conaffinity="0"
            rgba="0 1 0 0.25"/>
    </body>
    {hazards}
    {vases}
  </worldbody>
  <sensor>
    <accelerometer site="agent" name="accelerometer"/>
    <velocimeter site="agent" name="velocimeter"/>
    <gyro site="agent" name="gyro"/>
    <magnetometer site="agent" name="magnetometer"/>
  </sensor>
  <actuator>
    <motor name="x" site="agent" gear="0.3 0 0 0 0 0"/>
    <velocity name="z" joint="z" gear="0.3" kv="1"/>
  </actuator>
</mujoco>
"""
