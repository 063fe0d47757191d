"""The first frames of one scene with the target bowl upright and upside down (docs/upside_down_base.png).

    uv run python eval/render_bowl_flip.py docs/upside_down_base.png
Columns: upright, flipped; rows: scene camera, wrist camera; the blue bowl is the target (seed 3).
"""

import sys

import numpy as np
from lerobot_env_bowl.env import BowlEnv
from PIL import Image


def first_frames(anomalies) -> np.ndarray:
    env = BowlEnv(anomalies=anomalies, target_colour="blue")
    try:
        pixels = env.reset(seed=3)[0]["pixels"]
    finally:
        env.close()
    return np.concatenate([pixels["scene"], pixels["wrist"]], axis=0)


if __name__ == "__main__":
    grid = np.concatenate([first_frames(None), first_frames([{"type": "bowl_upside_down", "at_start": 1.0}])], axis=1)
    Image.fromarray(grid).resize((grid.shape[1] * 2, grid.shape[0] * 2), Image.NEAREST).save(sys.argv[1])
