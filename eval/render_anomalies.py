"""One frame per anomaly type from the same scene (docs/anomalies.png).

    uv run python eval/render_anomalies.py docs/anomalies.png

Columns: camera covered, bowl covered, bowl removed, bowl upside down, motion blur, hand in view,
lighting change, distractor; rows: wrist camera, scene camera. Each anomaly starts at the first step,
and the arm then holds still for `--hold_steps` control steps so that sliding ones (the hand) are in view.
"""

import argparse
from pathlib import Path

import numpy as np
from lerobot_env_bowl.env import BowlEnv
from PIL import Image

TYPES = ("camera_covered", "bowl_covered", "bowl_removed", "bowl_upside_down", "motion_blur",
         "hand_obstruction", "lighting_change", "distractor")
SEED = 3


def views(anomalies: list[dict] | None, hold_steps: int) -> dict[str, np.ndarray]:
    """The cameras' frames of seed SEED's scene (blue target) after `hold_steps` steps of holding still."""
    env = BowlEnv(anomalies=anomalies, target_colour="blue")
    try:
        pixels = env.reset(seed=SEED)[0]["pixels"]
        hold = np.zeros(env.action_space.shape, np.float32)  # no motion, gripper closed on the apple
        for _ in range(hold_steps):
            pixels = env.step(hold)[0]["pixels"]
    finally:
        env.close()
    return pixels


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("output", type=Path, help="the PNG to write")
    parser.add_argument("--types", nargs="+", choices=TYPES, default=list(TYPES), help="the columns, in order")
    parser.add_argument("--hold_steps", type=int, default=8)
    args = parser.parse_args(argv)
    columns = [views([{"type": t, "at_start": 1.0}], args.hold_steps) for t in args.types]
    grid = np.concatenate([np.concatenate([v["wrist"], v["scene"]], axis=0) for v in columns], axis=1)
    Image.fromarray(grid).save(args.output)


if __name__ == "__main__":
    main()
