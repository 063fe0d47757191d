"""The bowl scene behind LeRobot's `Robot` interface: a simulated Panda that takes joint-position targets.

The scene (lerobot_env_bowl) drives the hand through an end-effector weld, not through arm actuators; a
joint target is executed as that weld's target at the joints' forward kinematics, bounded per control
period by the scene's own per-step limits (0.03 m, 0.15 rad), so the arm moves like a rate-limited
position servo and its measured joints settle on the target. Each `send_action` advances the simulation
by one control period (1 / fps), anomalies included. The episode's ground truth (anomaly, success) is
only available through `ground_truth()`, never in the observation a policy sees.
"""

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from lerobot.robots.robot import Robot
from lerobot_env_bowl.constants import CAMERAS, MAX_ROTATION_PER_STEP, MAX_TRANSLATION_PER_STEP
from lerobot_env_bowl.env import R_DOWN, BowlEnv
from lerobot_env_bowl.scene import FINGER_HOLD, FINGER_OPEN
from scipy.spatial.transform import Rotation

from lerobot_robot_bowl_sim.config_bowl_sim import BowlSimConfig
from lerobot_robot_bowl_sim.kinematics import MujocoArmKinematics

JOINT_NAMES = tuple(f"joint_{i}" for i in range(1, 8))
MOTOR_KEYS = tuple(f"{name}.pos" for name in JOINT_NAMES) + ("gripper.pos",)
GRIPPER_OPEN_FROM = 0.5  # a gripper.pos command >= 0.5 opens the hand (lets go of the apple)
# agent_pos layout of lerobot_env_bowl (constants.STATE_NAMES): finger gap at 6, the 7 arm joints at 7..13.
GAP_INDEX, JOINTS = 6, slice(7, 14)


@dataclass(frozen=True)
class SimTruth:
    """What the simulator knows and a real robot would not tell: for tests and evaluation only."""

    anomaly: bool
    anomaly_type: str
    is_success: bool
    outcome: str  # "" while the episode runs; success, wrong_bowl, table, fell_off_table
    elapsed_s: float
    seed: int


def gripper_position(gap: float) -> float:
    """A finger gap (m) in gripper.pos units, those of its command: 0 holding the apple (or closed), 1
    fully open."""
    return float(np.clip((gap - 2 * FINGER_HOLD) / (2 * (FINGER_OPEN - FINGER_HOLD)), 0.0, 1.0))


def _euler(rotation: np.ndarray) -> np.ndarray:
    """The scene's (roll, pitch, yaw) of a grip-frame rotation, R = Rz(yaw) Ry(pitch) Rx(roll), relative
    to fingers-down."""
    yaw, pitch, roll = Rotation.from_matrix(R_DOWN.T @ rotation).as_euler("ZYX")
    return np.array([roll, pitch, yaw])


class BowlSim(Robot):
    config_class = BowlSimConfig
    name = "bowl_sim"

    def __init__(self, config: BowlSimConfig):
        super().__init__(config)
        self.config = config
        self.env: BowlEnv | None = None
        self.kinematics: MujocoArmKinematics | None = None
        self._obs: dict | None = None
        self._info: dict = {}
        self._seed = config.seed

    # ---- features ---------------------------------------------------------------------------
    @cached_property
    def observation_features(self) -> dict:
        size = self.config.image_size
        return {**{key: float for key in MOTOR_KEYS}, **{cam: (size, size, 3) for cam in CAMERAS}}

    @cached_property
    def action_features(self) -> dict:
        return {key: float for key in MOTOR_KEYS}

    # ---- lifecycle --------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self.env is not None

    def connect(self, calibrate: bool = True) -> None:
        if self.is_connected:
            raise RuntimeError(f"{self} is already connected")
        self.env = BowlEnv(image_size=self.config.image_size, control_hz=self.config.fps,
                           anomalies=self.config.anomalies, target_colour=self.config.target_colour)
        self.kinematics = MujocoArmKinematics(self.env.model)
        self._mocap = self.env.model.body_mocapid[self.env.model.body("ee_target").id]
        self.start_episode(self.config.seed)

    @property
    def is_calibrated(self) -> bool:
        return True  # a simulated arm's encoders need no calibration

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def disconnect(self) -> None:
        if self.env is not None:
            self.env.close()
        self.env, self.kinematics, self._obs = None, None, None

    def _connected(self) -> BowlEnv:
        if self.env is None:
            raise RuntimeError(f"{self} is not connected: call connect() first")
        return self.env

    # ---- episodes and ground truth ---------------------------------------------------------
    def start_episode(self, seed: int | None = None) -> None:
        """A new scene (bowl layout, start pose, target bowl, anomaly draw), seeded: the same seed gives
        the same episode. None: the next seed after the last episode's."""
        self._seed = self._seed + 1 if seed is None else seed
        self._obs, self._info = self._connected().reset(seed=self._seed)

    def ground_truth(self) -> SimTruth:
        env = self._connected()
        return SimTruth(anomaly=bool(self._info["anomaly"]), anomaly_type=self._info["anomaly_type"],
                        is_success=bool(self._info["is_success"]), outcome=self._info["outcome"],
                        elapsed_s=env.elapsed_s, seed=self._seed)

    @property
    def task_description(self) -> str:
        return self._connected().task_description

    # ---- I/O --------------------------------------------------------------------------------
    def measured_joints(self) -> np.ndarray:
        self._connected()
        return self._obs["agent_pos"][JOINTS].astype(np.float64)

    def get_observation(self) -> dict:
        self._connected()
        joints = self.measured_joints()
        observation = {f"{name}.pos": float(q) for name, q in zip(JOINT_NAMES, joints, strict=True)}
        observation["gripper.pos"] = gripper_position(float(self._obs["agent_pos"][GAP_INDEX]))
        observation.update({cam: self._obs["pixels"][cam].copy() for cam in CAMERAS})
        return observation

    def send_action(self, action: dict) -> dict:
        """Sets the joint and gripper targets and advances one control period. Returns the action sent."""
        env = self._connected()
        missing = [key for key in MOTOR_KEYS if key not in action]
        if missing:
            raise ValueError(f"bowl_sim action lacks {missing}; it needs {list(MOTOR_KEYS)}")
        target = np.array([float(action[key]) for key in MOTOR_KEYS])
        if not np.all(np.isfinite(target)):
            raise ValueError(f"bowl_sim got a non-finite action {target.tolist()}; refusing to move the arm")
        joints = np.clip(target[:-1], self.kinematics.low, self.kinematics.high)
        position, rotation = self.kinematics.pose(joints)
        mocap_rot = Rotation.from_quat(env.data.mocap_quat[self._mocap], scalar_first=True).as_matrix()
        step = np.empty(7)
        step[:3] = np.clip(position - env.data.mocap_pos[self._mocap], -MAX_TRANSLATION_PER_STEP,
                           MAX_TRANSLATION_PER_STEP)
        step[3:6] = np.clip(_euler(rotation) - _euler(mocap_rot), -MAX_ROTATION_PER_STEP,
                            MAX_ROTATION_PER_STEP)
        step[6] = 1.0 if target[-1] >= GRIPPER_OPEN_FROM else 0.0
        self._obs, _, _, _, self._info = env.step(step)
        return {key: float(value) for key, value in zip(MOTOR_KEYS, np.append(joints, target[-1]), strict=True)}
