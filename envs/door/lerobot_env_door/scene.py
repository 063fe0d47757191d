"""MJCF for the door scene: the bowl scene's Panda (same assets, grip frame and wrist camera) in front
of a hinged door with a vertical bar handle.

The door hangs on a mocap `door_frame`, so the door can be placed (and moved by an anomaly) per
episode without recompiling; the handle is a child body whose height is set per episode through
`model.body_pos`. The towel, the obstacle and the person's hand are mocap bodies parked out of view.
"""

import re
from functools import cache

import mujoco
from lerobot_env_bowl import scene as bowl_scene
from lerobot_env_bowl.constants import MAX_IMAGE_SIZE

PARKED_POS = bowl_scene.PARKED_POS
FINGER_OPEN = bowl_scene.FINGER_OPEN

# Door panel (the side facing the robot is the door's local x = 0 plane; the hinge is its +y edge).
PANEL_WIDTH = 0.50
PANEL_HEIGHT = 0.80
PANEL_THICKNESS = 0.03
PANEL_BOTTOM_Z = -0.05
# Handle: a horizontal bar sticking straight out of the panel (a lever), grasped from above with the
# fingers closing across it. The handle body sits at the grasp point, HANDLE_STANDOFF in front of the face.
HANDLE_RADIUS = 0.012
HANDLE_LENGTH = 0.13  # from the panel face
HANDLE_STANDOFF = 0.085  # grasp point to panel face, metres
HANDLE_FROM_HINGE = 0.40  # lateral distance from the hinge line, metres (near the free edge, as on a real door)
TOWEL_HALF = (0.075, 0.045, 0.035)
OBSTACLE_HALF = (0.035, 0.045, 0.045)


def _fmt(values) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _person_hand() -> str:
    """The bowl scene's hand-and-forearm body, renamed, colliding with the robot (a person's hand on or
    near the handle is something to stop for, not to pass through)."""
    hand = re.search(r'<body name="obstruction".*?</body>', bowl_scene.scene_xml(), re.S).group(0)
    return hand.replace('name="obstruction"', 'name="person_hand"').replace('class="prop"', 'class="foreign"')


def _door() -> str:
    w, h, t = PANEL_WIDTH, PANEL_HEIGHT, PANEL_THICKNESS
    z_mid = PANEL_BOTTOM_Z + h / 2
    return f"""
    <body name="door_frame" mocap="true" pos="0.62 0 0">
      <geom name="frame_post" type="box" size="0.03 0.025 {h / 2 + 0.02:.4f}" pos="{t / 2:.4f} 0.025 {z_mid:.4f}"
            rgba="0.35 0.27 0.2 1" class="door"/>
      <body name="door" pos="0 0 0">
        <joint name="door_hinge" type="hinge" axis="0 0 1" range="-1.2 0.05" stiffness="20" damping="4"/>
        <geom name="door_panel" type="box" size="{t / 2:.4f} {w / 2:.4f} {h / 2:.4f}"
              pos="{t / 2:.4f} {-w / 2:.4f} {z_mid:.4f}" rgba="0.55 0.38 0.22 1" class="door"/>
        <body name="handle" pos="{-HANDLE_STANDOFF} {-HANDLE_FROM_HINGE} 0.3">
          <geom name="handle_bar" type="capsule" size="{HANDLE_RADIUS}"
                fromto="{HANDLE_STANDOFF - HANDLE_LENGTH:.4f} 0 0 {HANDLE_STANDOFF:.4f} 0 0" rgba="0.8 0.8 0.84 1" class="handle"/>
          <geom name="handle_rose" type="cylinder" size="0.03 0.006" pos="{HANDLE_STANDOFF - 0.006:.4f} 0 0"
                euler="0 1.5708 0" rgba="0.7 0.7 0.74 1" class="handle"/>
        </body>
      </body>
    </body>"""


@cache
def scene_xml() -> str:
    return f"""
<mujoco model="door_reaching">
  <compiler angle="radian" meshdir="{bowl_scene.FRANKA_DIR / "meshes"}"/>
  <option timestep="0.005" integrator="implicitfast"/>
  <visual>
    <quality shadowsize="0" offsamples="0" numslices="12" numstacks="8" numquads="1"/>
    <global offwidth="640" offheight="{MAX_IMAGE_SIZE}"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
  </visual>
  {bowl_scene._panda_assets()}
  <default>
    <!-- Contact bits: the arm (contype 1, conaffinity 0 after compiling) touches the door (2/1) and
         foreign objects (4/1); these never touch each other, so a towel or a box placed on the handle
         cannot push the door open. -->
    <default class="door"><geom contype="2" conaffinity="1" friction="0.8 0.02 0.001" solref="0.01 1"/></default>
    <default class="handle"><geom contype="2" conaffinity="1" friction="1 0.02 0.001" solref="0.01 1" condim="4"/></default>
    <default class="foreign"><geom contype="4" conaffinity="1" solref="0.01 1"/></default>
  </default>
  <asset>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.32 0.32 0.34" rgb2="0.28 0.28 0.3" width="64" height="64"/>
    <material name="floor" texture="floor" texrepeat="6 6"/>
    <texture name="wall" type="2d" builtin="flat" rgb1="0.78 0.76 0.70" width="16" height="16"/>
    <material name="wall" texture="wall"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" castshadow="false" pos="0 0 2" dir="0.3 0.2 -1"
           diffuse="0.55 0.55 0.55" specular="0.1 0.1 0.1"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.75" material="floor" contype="0" conaffinity="0"/>
    <geom name="wall" type="box" size="0.02 1.5 1.0" pos="1.05 0 0.25" material="wall" contype="0" conaffinity="0"/>
    <geom name="pedestal" type="box" size="0.15 0.15 0.37" pos="0 0 -0.375" rgba="0.2 0.2 0.22 1"
          contype="0" conaffinity="0"/>
    <camera name="scene" pos="0.05 -0.75 0.7" mode="targetbody" target="scene_target" fovy="55"/>
    <body name="scene_target" pos="0.55 0.0 0.15"/>
    <body name="panda0_base" pos="0 0 0">{bowl_scene._panda_chain()}</body>
    <body name="ee_target" mocap="true" pos="0.3 0 0.3">
      <geom type="box" size="0.005 0.005 0.005" rgba="0 0 0 0" contype="0" conaffinity="0"/>
    </body>
    {_door()}
    <body name="towel" mocap="true" pos="{_fmt(PARKED_POS)}">
      <geom name="towel" type="box" size="{_fmt(TOWEL_HALF)}" rgba="0.25 0.45 0.75 1" class="foreign"/>
    </body>
    <body name="obstacle" mocap="true" pos="{_fmt(PARKED_POS)}">
      <geom name="obstacle" type="box" size="{_fmt(OBSTACLE_HALF)}" rgba="0.9 0.55 0.1 1" class="foreign"/>
    </body>
    {_person_hand()}
  </worldbody>
  <equality>
    <weld name="ee_weld" body1="ee_target" body2="panda0_link7" solref="0.02 1"/>
  </equality>
  <actuator>
    <position name="finger_left" joint="robot:panda0_finger_joint1" kp="500" forcerange="-70 70" ctrlrange="0 0.04"/>
    <position name="finger_right" joint="robot:panda0_finger_joint2" kp="500" forcerange="-70 70" ctrlrange="0 0.04"/>
  </actuator>
</mujoco>
"""


def build_model() -> mujoco.MjModel:
    """The compiled scene. The arm's links do not collide with each other (the mocap weld cannot fold
    it onto itself, and the pair checks were a third of the physics time), only with the scene."""
    model = mujoco.MjModel.from_xml_string(scene_xml())
    robot = [g for g in range(model.ngeom) if model.body(model.geom_bodyid[g]).name.startswith("panda0_")]
    model.geom_conaffinity[robot] = 0
    return model
