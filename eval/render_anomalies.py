"""One frame per anomaly type from the same scene (docs/anomalies.png).

    uv run python eval/render_anomalies.py docs/anomalies.png
Columns: camera covered, bowl covered, bowl removed, bowl upside down, motion blur, hand in view,
lighting change, distractor; rows: wrist camera, scene camera. Each anomaly starts at the first step,
and the arm then holds still for `HOLD_STEPS` control steps so that sliding ones (the hand) are in view.
"""

import sys

import numpy as np
from lerobot_env_bowl.env import BowlEnv
from PIL import Image

TYPES = ("camera_covered", "bowl_covered", "bowl_removed", "bowl_upside_down", "motion_blur",
         "hand_obstruction", "lighting_change", "distractor")
SEED = 3
HOLD_STEPS = 8


def frames_of(anomaly_type: str) -> np.ndarray:
    env = BowlEnv(anomalies=[{"type": anomaly_type, "at_start": 1.0}], target_colour="blue")
    try:
        env.reset(seed=SEED)
        hold = np.zeros(env.action_space.shape, np.float32)  # no motion, gripper closed on the apple
        for _ in range(HOLD_STEPS):
            observation = env.step(hold)[0]
    finally:
        env.close()
    return np.concatenate([observation["pixels"]["wrist"], observation["pixels"]["scene"]], axis=0)


if __name__ == "__main__":
    grid = np.concatenate([frames_of(t) for t in TYPES], axis=1)
    Image.fromarray(grid).save(sys.argv[1])
