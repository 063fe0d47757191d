"""On-disk artifacts the command-line tests load by path: the tiny ACT checkpoint and a small real
detector (random-init ResNet-18 over the sim's own nominal wrist frames), built in seconds."""

import sys
from pathlib import Path

import numpy as np
from lerobot_robot_bowl_sim import BowlSim, BowlSimConfig
from policy_kit import save_tiny_act
from rollout_kit import IMAGE_SIZE, drift_policy

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "detector"))

from detector_kit import make_detector  # noqa: E402


def build_artifacts(root: Path, seed: int = 3, feature_layer: str = "layer4") -> tuple[Path, Path]:
    """(policy dir, detector dir). The detector's threshold sits at 3x its largest nominal score."""
    robot = BowlSim(BowlSimConfig(image_size=IMAGE_SIZE, seed=seed))
    robot.connect()
    try:
        observation = robot.get_observation()
        centre = np.array([observation[k] for k in robot.action_features])
        frames = []
        for _ in range(12):
            frames.append(observation["wrist"])
            robot.send_action(drift_policy(observation, 0.005))
            observation = robot.get_observation()
    finally:
        robot.disconnect()
    bank = np.stack(frames)
    detector = make_detector(bank[::2], image_size=IMAGE_SIZE, feature_layer=feature_layer)
    detector.threshold = float(3 * max(detector.score(bank[1::2]).max(), 1e-3))
    detector.save_pretrained(root / "detector")
    return save_tiny_act(root / "policy", IMAGE_SIZE, centre), root / "detector"
