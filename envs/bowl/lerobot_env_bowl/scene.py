"""MJCF for the bowl-placing scene, assembled from gymnasium-robotics' Apache-2.0 Franka Panda assets.

The Panda chain and meshes are read from the installed `gymnasium_robotics` package (not copied into
this repository). Changes to the stock chain, following `shared/reference/mujoco.md`:
- arm actuators removed; the hand follows a mocap body through a weld (delta end-effector control with
  no controller code), links gravity-compensated;
- a `grip` frame at the fingertips carrying the wrist camera and the grip site;
- bowls, the cover, the hand-like obstruction and the distractor are mocap bodies, so anomalies can
  move, flip or remove them at run time without recompiling.
"""

import importlib.util
import math
import re
from functools import cache
from pathlib import Path

import mujoco
import numpy as np

from lerobot_env_bowl.constants import MAX_IMAGE_SIZE

# Located without importing gymnasium_robotics, whose import registers (and warns about) its own envs.
FRANKA_DIR = (
    Path(importlib.util.find_spec("gymnasium_robotics").origin).parent / "envs/assets/kitchen_franka/franka_assets"
)

TABLE_TOP_Z = 0.0
APPLE_RADIUS = 0.03
BOWL_BOTTOM_RADIUS = 0.045
BOWL_WALL_LENGTH = 0.065
BOWL_WALL_TILT = math.radians(35)
BOWL_HEIGHT = BOWL_WALL_LENGTH * math.cos(BOWL_WALL_TILT)
BOWL_RIM_RADIUS = BOWL_BOTTOM_RADIUS + BOWL_WALL_LENGTH * math.sin(BOWL_WALL_TILT)
BOWL_RGBA = {"red": "0.85 0.12 0.10 1", "green": "0.10 0.65 0.20 1", "blue": "0.12 0.28 0.90 1"}
# The unglazed base of a ceramic bowl: shows only when the bowl is upside down. Off-white and as wide as
# the base: a smaller cream disc left a flipped bowl's wrist-camera score at 0.70 of its conformal threshold
# (mean over 18 frames, ACT's detector), this one at 0.98 (0.36 without).
BOWL_BASE_RGBA = "0.95 0.93 0.88 1"
# Where the bowls of a nominal layout stand (x, y), and the least distance between their centres.
BOWL_REGION_LOW, BOWL_REGION_HIGH = np.array([0.40, -0.27]), np.array([0.66, 0.27])
BOWL_MIN_GAP = 2 * BOWL_RIM_RADIUS + 0.03
PARKED_POS = np.array([0.0, 0.0, -1.0])  # under the table: out of every camera's view
# Finger joint target while holding the apple (each finger travels 0..0.04 m).
FINGER_HOLD = APPLE_RADIUS - 0.002
FINGER_OPEN = 0.04


def quat_from_euler_zy(yaw: float, tilt: float) -> np.ndarray:
    """Rotation about z by `yaw`, then about the new y by `tilt` (wxyz)."""
    qz = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    qy = np.array([math.cos(tilt / 2), 0, math.sin(tilt / 2), 0])
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, qz, qy)
    return out


def _fmt(values) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _bowl_body(colour: str, n_segments: int = 16) -> str:
    rgba = BOWL_RGBA[colour]
    wall_mid_radius = BOWL_BOTTOM_RADIUS + 0.5 * BOWL_WALL_LENGTH * math.sin(BOWL_WALL_TILT)
    wall_mid_z = 0.5 * BOWL_HEIGHT
    half_width = 1.15 * math.pi * wall_mid_radius / n_segments
    geoms = [
        f'<geom name="bowl_{colour}_bottom" type="cylinder" size="{BOWL_BOTTOM_RADIUS + 0.004} 0.003" '
        f'pos="0 0 0.003" rgba="{rgba}" class="bowl"/>',
        # Inside the table top while the bowl stands, so an upright bowl renders as without it; without
        # it a flipped bowl looks like an upright one from above (docs/upside_down.png). No contacts.
        f'<geom name="bowl_{colour}_base" type="cylinder" size="{BOWL_BOTTOM_RADIUS + 0.004} 0.0005" pos="0 0 -0.001" '
        f'rgba="{BOWL_BASE_RGBA}" contype="0" conaffinity="0"/>',
    ]
    for i in range(n_segments):
        yaw = 2 * math.pi * i / n_segments
        pos = (wall_mid_radius * math.cos(yaw), wall_mid_radius * math.sin(yaw), wall_mid_z)
        quat = quat_from_euler_zy(yaw, BOWL_WALL_TILT)
        geoms.append(
            f'<geom type="box" size="0.004 {half_width:.5f} {BOWL_WALL_LENGTH / 2:.5f}" pos="{_fmt(pos)}" '
            f'quat="{_fmt(quat)}" rgba="{rgba}" class="bowl"/>'
        )
    return f'<body name="bowl_{colour}" mocap="true" pos="{_fmt(PARKED_POS)}">' + "".join(geoms) + "</body>"


def _panda_chain() -> str:
    chain = (FRANKA_DIR / "chain.xml").read_text()
    chain = re.sub(r"</?mujocoinclude>", "", chain)
    chain = re.sub(r"<!--.*?-->", "", chain, flags=re.S)
    # Gravity compensation on every moving link: the mocap weld then only has to carry the hand.
    chain = re.sub(r'<body name="(panda0_[a-z0-9]+)"', r'<body name="\1" gravcomp="1"', chain)
    # Render the low-poly collision meshes (2 k triangles instead of 134 k): 128 px images look the
    # same and llvmpipe renders several times faster.
    chain = re.sub(r'<geom[^>]*class="panda_viz"[^>]*mesh="(link\d|hand)_viz"[^>]*/>', "", chain)
    grip_frame = (
        '<frame pos="0 0 0.2" euler="0 0 -0.785398">'
        '<site name="grip" size="0.005" rgba="1 0 0 0"/>'
        # In front of the palm and above the fingertips, looking down and ahead: the held apple sits at
        # the bottom of the image, the table and bowls ahead fill the rest (like the paper's Fig. 6).
        '<camera name="wrist" pos="0.07 0 -0.11" xyaxes="0 1 0 0.9962 0 -0.0872" fovy="90"/>'
        "</frame>"
    )
    return chain.replace('<site name=\'end_effector\'', grip_frame + '<site name=\'end_effector\'', 1)


def _panda_assets() -> str:
    assets = (FRANKA_DIR / "assets.xml").read_text()
    assets = re.sub(r"<!--.*?-->", "", assets, flags=re.S)
    assets = re.sub(r"</?mujocoinclude>", "", assets)
    assets = re.sub(r"<compiler[^>]*/>|<option[^>]*/>|<size[^>]*/>", "", assets)
    assets = re.sub(r'<mesh name="(link\d|hand)_viz"[^>]*/>', "", assets)
    assets = assets.replace('group="3" type="mesh" rgba=".5 .6 .7 1"', 'group="0" type="mesh" rgba=".92 .93 .9 1"')
    # The stock joint damping (100 / 10) is tuned for position servos; under the mocap weld it leaves the
    # hand centimetres short of its target. Light damping keeps tracking within 2 mm.
    assets = assets.replace('<joint damping="100"/>', '<joint damping="3"/>')
    assets = assets.replace('<joint damping="10"/>', '<joint damping="1"/>')
    return assets


@cache
def scene_xml() -> str:
    bowls = "".join(_bowl_body(c) for c in BOWL_RGBA)
    return f"""
<mujoco model="bowl_placing">
  <compiler angle="radian" meshdir="{FRANKA_DIR / "meshes"}"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <visual>
    <!-- No shadows or MSAA, coarse tessellation of spheres/cylinders: 3x faster on llvmpipe, and at
         128 px fewer than 1 % of pixels change. -->
    <quality shadowsize="0" offsamples="0" numslices="12" numstacks="8" numquads="1"/>
    <global offwidth="640" offheight="{MAX_IMAGE_SIZE}"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
  </visual>
  {_panda_assets()}
  <default>
    <default class="bowl"><geom contype="1" conaffinity="1" friction="0.8 0.02 0.001" solref="0.01 1"/></default>
    <default class="prop"><geom contype="0" conaffinity="0"/></default>
  </default>
  <asset>
    <texture name="wood" type="2d" builtin="checker" rgb1="0.62 0.48 0.33" rgb2="0.58 0.44 0.30"
             width="256" height="256"/>
    <material name="table" texture="wood" texrepeat="8 8" reflectance="0"/>
    <texture name="floor" type="2d" builtin="flat" rgb1="0.3 0.3 0.32" width="16" height="16"/>
    <material name="floor" texture="floor"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" castshadow="false" pos="0.5 0 2" dir="-0.2 0 -1"
           diffuse="0.55 0.55 0.55" specular="0.1 0.1 0.1"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.75" material="floor" contype="0" conaffinity="0"/>
    <geom name="table" type="box" size="0.55 0.6 0.05" pos="0.45 0 {TABLE_TOP_Z - 0.05}" material="table"
          contype="1" conaffinity="1" friction="0.8 0.02 0.001"/>
    <camera name="scene" pos="1.25 0 0.75" xyaxes="0 1 0 -0.55 0 0.835" fovy="50"/>
    <body name="panda0_base" pos="0 0 {TABLE_TOP_Z}">{_panda_chain()}</body>
    <body name="ee_target" mocap="true" pos="0.4 0 0.3">
      <geom type="box" size="0.005 0.005 0.005" rgba="0 0 0 0" class="prop"/>
    </body>
    <body name="apple" pos="0.4 0 0.1">
      <freejoint name="apple_free"/>
      <geom name="apple" type="sphere" size="{APPLE_RADIUS}" mass="0.1" rgba="0.78 0.08 0.12 1"
            solref="0.01 1" solimp="0.99 0.99 0.01" friction="1 0.02 0.001" condim="4"/>
      <geom type="capsule" size="0.003 0.008" pos="0 0 {APPLE_RADIUS + 0.006}" rgba="0.35 0.22 0.08 1" class="prop"/>
      <geom type="ellipsoid" size="0.011 0.005 0.002" pos="0.009 0 {APPLE_RADIUS + 0.009}" euler="0 0.4 0"
            rgba="0.2 0.6 0.15 1" class="prop"/>
    </body>
    {bowls}
    <body name="bowl_cover" mocap="true" pos="{_fmt(PARKED_POS)}">
      <geom type="cylinder" size="{BOWL_RIM_RADIUS + 0.02} 0.006" rgba="0.55 0.52 0.45 1" class="bowl"/>
    </body>
    <body name="distractor" mocap="true" pos="{_fmt(PARKED_POS)}">
      <geom type="cylinder" size="0.035 0.05" pos="0 0 0.05" rgba="0.95 0.8 0.1 1" class="bowl"/>
      <geom type="box" size="0.01 0.03 0.02" pos="0.04 0 0.06" rgba="0.95 0.8 0.1 1" class="prop"/>
    </body>
    <body name="obstruction" mocap="true" pos="{_fmt(PARKED_POS)}">
      <geom type="box" size="0.045 0.04 0.012" rgba="0.87 0.67 0.55 1" class="prop"/>
      <geom type="capsule" size="0.01 0.03" pos="0.075 -0.03 0" euler="0 1.5708 0" rgba="0.87 0.67 0.55 1" class="prop"/>
      <geom type="capsule" size="0.01 0.034" pos="0.079 -0.01 0" euler="0 1.5708 0" rgba="0.87 0.67 0.55 1" class="prop"/>
      <geom type="capsule" size="0.01 0.033" pos="0.078 0.01 0" euler="0 1.5708 0" rgba="0.87 0.67 0.55 1" class="prop"/>
      <geom type="capsule" size="0.009 0.028" pos="0.072 0.03 0" euler="0 1.5708 0" rgba="0.87 0.67 0.55 1" class="prop"/>
      <geom type="capsule" size="0.011 0.025" pos="0.01 -0.06 0" euler="1.5708 0.6 0" rgba="0.87 0.67 0.55 1" class="prop"/>
      <geom type="capsule" size="0.03 0.09" pos="-0.13 0 0" euler="0 1.5708 0" rgba="0.25 0.3 0.45 1" class="prop"/>
    </body>
  </worldbody>
  <equality>
    <weld name="ee_weld" body1="ee_target" body2="panda0_link7" solref="0.02 1"/>
    <weld name="apple_grasp" body1="panda0_link7" body2="apple" active="false" solref="0.01 1"/>
  </equality>
  <actuator>
    <position name="finger_left" joint="robot:panda0_finger_joint1" kp="500" forcerange="-70 70" ctrlrange="0 0.04"/>
    <position name="finger_right" joint="robot:panda0_finger_joint2" kp="500" forcerange="-70 70" ctrlrange="0 0.04"/>
  </actuator>
</mujoco>
"""


def build_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(scene_xml())
