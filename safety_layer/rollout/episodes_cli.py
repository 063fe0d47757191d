"""Seeded episodes on a simulated robot through LeRobot's rollout loop, with or without the layer:

    python -m safety_layer.rollout.episodes_cli --robot.type=bowl_sim --robot.fps=10 --fps=10 \
        --policy.path=CKPT --n_episodes=50 --seed=200000 --safety.detector.path=DET \
        --safety.success_model.path=SM --output_dir=OUT [--safety.enabled=false] [--robot.anomalies=paper]

Writes OUT/episodes_info.json (pc_success, each episode's outcome, the guard's tick counts).
"""

import json
import sys

from lerobot.configs import parser
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot.utils.utils import init_logging

from safety_layer.cli.eval import check_policy_path
from safety_layer.rollout.cli import parse_with
from safety_layer.rollout.episodes import SafetyEpisodesConfig, run_episodes


@parser.wrap()
def _parse(cfg: SafetyEpisodesConfig) -> SafetyEpisodesConfig:
    return cfg


def main() -> None:
    init_logging()
    register_third_party_plugins()
    check_policy_path(sys.argv[1:])
    info = run_episodes(parse_with(_parse))
    print(json.dumps({k: v for k, v in info.items() if k != "episodes"}))


if __name__ == "__main__":
    main()
