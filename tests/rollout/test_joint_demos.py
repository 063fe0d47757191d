"""The scripted expert's demonstrations as joint-space demos for the simulated robot: replayed through
`send_action`, a converted episode succeeds as the recorded one did."""

import os
import subprocess
import sys

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot_robot_bowl_sim import MOTOR_KEYS, BowlSim, BowlSimConfig
from lerobot_robot_bowl_sim.joint_demos import convert

pytestmark = pytest.mark.slow  # records an expert episode (bowl-record starts MuJoCo and LeRobot)


def test_a_converted_expert_episode_replays_to_success(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    subprocess.run([sys.executable, "-m", "lerobot_env_bowl.record", f"--root={tmp_path / 'src'}", "--n_episodes=1",
                    "--seed=0", "--env.image_size=32"], env=env, check=True, capture_output=True, timeout=600)
    demos = convert(tmp_path / "src", tmp_path / "joint")
    assert demos.meta.features["action"]["names"] == list(MOTOR_KEYS)
    dataset = LeRobotDataset("local/joint", root=tmp_path / "joint")
    robot = BowlSim(BowlSimConfig(image_size=32, fps=dataset.fps, seed=0))
    robot.connect()
    try:
        np.testing.assert_allclose(dataset[0]["observation.state"].numpy()[:7], robot.measured_joints(), atol=1e-5)
        for i in range(dataset.num_frames):
            robot.send_action(dict(zip(MOTOR_KEYS, dataset[i]["action"].tolist(), strict=True)))
            if robot.ground_truth().outcome:
                break
        assert robot.ground_truth().is_success
    finally:
        robot.disconnect()
