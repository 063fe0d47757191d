"""What a clean hand-back costs a policy: nominal episodes in which a scripted scorer flags the frames
from a fixed step on for a fixed number of frames and then sees nothing, so the ladder pauses (ER1),
escalates while the flags last (ER2, ER3), and hands back once they stop (from a start pose with
--hand_back_from_start=true). Compared, episode by episode, with the same seeds' nominal episodes
without the layer, it measures the policy's own loss from being stopped, moved and reset, with no
detector or anomaly involved. Every flag after the probe's own goes to safety-eval:

    uv run python eval/handback_probe.py --alarm_step=4 --alarm_frames=2 -- --policy.path=CKPT --env.type=bowl \
        --eval.n_episodes=50 --seed=S --safety=true --success_model.path=SM --hand_back_from_start=true \
        --output_dir=OUT
"""

import argparse
import logging
import sys

import numpy as np
from lerobot.utils.import_utils import register_third_party_plugins

from safety_layer.cli.eval import eval_safety, parse_config
from safety_layer.detector.debounce import NofMDebounce


class ScriptedAlarm:
    """Scores 1 on `alarm_frames` frames of each episode from frame `alarm_step` on (2 are enough for a
    2-of-3 debounce) and 0 on every other frame, against a threshold of 0.5."""

    threshold = 0.5

    def __init__(self, camera_key: str, alarm_step: int, alarm_frames: int = 2):
        self.camera_keys = (camera_key,)
        self.alarm_step, self.alarm_frames = alarm_step, alarm_frames
        self._frames_seen = 0

    def score_views(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        n = len(views[self.camera_keys[0]])
        steps = np.arange(self._frames_seen, self._frames_seen + n)
        self._frames_seen += n
        return {"scripted": ((steps >= self.alarm_step) & (steps < self.alarm_step + self.alarm_frames)).astype(np.float32)}

    def make_debouncer(self) -> NofMDebounce:
        return NofMDebounce(2, 3)

    def reset(self) -> None:
        self._frames_seen = 0

    def observe(self, views: dict[str, np.ndarray]) -> None:
        self._frames_seen += len(views[self.camera_keys[0]])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--alarm_step", type=int, default=4)
    parser.add_argument("--alarm_frames", type=int, default=2)
    parser.add_argument("--camera_key", default="observation.images.wrist")
    args, eval_args = parser.parse_known_args()
    logging.basicConfig(level=logging.INFO)
    register_third_party_plugins()
    sys.argv = [sys.argv[0], *[a for a in eval_args if a != "--"]]
    eval_safety(parse_config(), detector=ScriptedAlarm(args.camera_key, args.alarm_step, args.alarm_frames))


if __name__ == "__main__":
    main()
