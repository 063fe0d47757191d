"""The simulated bowl robot as LeRobot sees it: its features, joint-position control, seeded
determinism, anomaly injection, and the ground truth kept out of the observation."""

import numpy as np
import pytest
from lerobot.robots import make_robot_from_config
from lerobot.robots.config import RobotConfig
from lerobot_robot_bowl_sim import MOTOR_KEYS, BowlSim, BowlSimConfig
from rollout_kit import IMAGE_SIZE, drift_policy, joints_of


def test_lerobot_builds_it_from_its_registered_type():
    config = RobotConfig.get_choice_class("bowl_sim")(image_size=IMAGE_SIZE)
    robot = make_robot_from_config(config)
    assert isinstance(robot, BowlSim) and not robot.is_connected and robot.is_calibrated
    assert list(robot.action_features) == list(MOTOR_KEYS)
    cameras = {k: v for k, v in robot.observation_features.items() if isinstance(v, tuple)}
    assert cameras == {"wrist": (IMAGE_SIZE, IMAGE_SIZE, 3), "scene": (IMAGE_SIZE, IMAGE_SIZE, 3)}
    with pytest.raises(RuntimeError, match="not connected"):
        robot.get_observation()


def test_observation_matches_its_features_and_hides_the_ground_truth(robot):
    observation = robot.get_observation()
    assert set(observation) == set(robot.observation_features)
    assert observation["wrist"].dtype == np.uint8 and observation["wrist"].shape == (IMAGE_SIZE, IMAGE_SIZE, 3)
    assert not any("anomaly" in k or "success" in k for k in observation)
    truth = robot.ground_truth()
    assert truth.outcome == "" and not truth.is_success and truth.seed == 3


def test_joint_targets_are_reached_and_sending_the_measured_joints_holds(robot):
    start = robot.measured_joints()
    for _ in range(10):
        robot.send_action(robot.get_observation())  # the measured joints as targets: a hold
    assert np.abs(robot.measured_joints() - start).max() < 0.005
    target = start + 0.1
    action = {**dict(zip(MOTOR_KEYS[:-1], target, strict=True)), "gripper.pos": 0.0}
    for _ in range(30):
        robot.send_action(action)
    assert np.abs(robot.measured_joints() - target).max() < 0.03
    assert robot.get_observation()["gripper.pos"] < 0.5  # still holding the apple


def test_same_seed_same_episode(robot):
    def run() -> tuple[np.ndarray, np.ndarray]:
        robot.start_episode(11)
        for _ in range(5):
            robot.send_action(drift_policy(robot.get_observation(), 0.01))
        observation = robot.get_observation()
        return joints_of(observation), observation["scene"]

    (joints_a, scene_a), (joints_b, scene_b) = run(), run()
    np.testing.assert_array_equal(joints_a, joints_b)
    np.testing.assert_array_equal(scene_a, scene_b)
    robot.start_episode(12)
    assert not np.array_equal(robot.get_observation()["scene"], scene_a)


def test_anomaly_suite_is_injected_and_reported_only_through_ground_truth():
    robot = BowlSim(BowlSimConfig(image_size=IMAGE_SIZE, anomalies="camera_covered", seed=5, fps=10))
    robot.connect()
    try:
        seen = []
        for _ in range(60):
            robot.send_action(robot.get_observation())
            seen.append(robot.ground_truth().anomaly_type)
        assert "camera_covered" in seen
    finally:
        robot.disconnect()


def test_bad_actions_are_refused_with_the_key(robot):
    action = robot.get_observation()
    with pytest.raises(ValueError, match="lacks"):
        robot.send_action({k: v for k, v in action.items() if k != "joint_3.pos"})
    with pytest.raises(ValueError, match="non-finite"):
        robot.send_action({**action, "joint_1.pos": float("nan")})


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="robot.image_size"):
        BowlSimConfig(image_size=0)
    with pytest.raises(ValueError, match="robot.target_colour"):
        BowlSimConfig(target_colour="purple")
