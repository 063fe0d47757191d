"""The MuJoCo bowl scene behind LeRobot's `Robot` interface (`--robot.type=bowl_sim`), discovered by
LeRobot's `lerobot_robot_` plugin prefix."""

from lerobot_robot_bowl_sim.bowl_sim import MOTOR_KEYS, BowlSim, SimTruth
from lerobot_robot_bowl_sim.config_bowl_sim import BowlSimConfig
from lerobot_robot_bowl_sim.kinematics import MujocoArmKinematics

__all__ = ["MOTOR_KEYS", "BowlSim", "BowlSimConfig", "MujocoArmKinematics", "SimTruth"]
