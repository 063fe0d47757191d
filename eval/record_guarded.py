"""Guarded rollouts as a LeRobot dataset: a policy with the safety layer deciding every executed action,
recorded by `bowl-record`'s writer. Each frame holds the observation, the action the layer executed and
the ground-truth anomaly label, so the frames labelled nominal after an anomaly, the views a policy
reaches once the layer has recovered, can go into a detector's bank (`safety-extend-detector`). The
flags after `--` are safety-eval's, with --safety=true:

    uv run python eval/record_guarded.py --root=DIR --repo_id=local/NAME --n_episodes=50 --seed=60000 -- \
        --policy.path=CKPT --env.type=bowl --safety=true --detector.path=DET --detector.threshold=conformal \
        --success_model.path=SM --hand_back_from_start=true --anomalies=paper
"""

import argparse
import logging
import sys
from pathlib import Path

import numpy as np
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot.utils.random_utils import set_seed
from lerobot_env_bowl.record import PolicyActor, RecordConfig, record

from safety_layer.cli.eval import layer_config, load_safety_artifacts, parse_config
from safety_layer.layer import SafetyLayer


class GuardedActor:
    """A `bowl-record` actor: the policy's observation and action processing from `PolicyActor`, with the
    layer choosing each action."""

    def __init__(self, base: PolicyActor, layer: SafetyLayer):
        self.base, self.layer = base, layer
        self._episode_seed: int | None = None

    def seed(self, seed: int) -> None:
        """Each episode's seed also reseeds torch, numpy and random, as safety-eval's paired episodes do,
        so a stochastic policy's episode replays the same whatever was recorded before it."""
        self._episode_seed = seed
        set_seed(seed)

    def reset(self) -> None:
        self.layer.reset(episode_seed=self._episode_seed)

    def act(self, observation: dict, task: str) -> np.ndarray:
        action = self.layer.select_action(self.base.lerobot_observation(observation, task))
        return self.base.env_post({"action": action})["action"][0].cpu().numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, required=True)
    parser.add_argument("--repo_id", default="local/guarded")
    parser.add_argument("--n_episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=60000)
    args, eval_args = parser.parse_known_args()
    logging.basicConfig(level=logging.INFO)
    register_third_party_plugins()
    sys.argv = [sys.argv[0], *[a for a in eval_args if a != "--"]]
    cfg = parse_config()
    if not cfg.safety:
        raise SystemExit("record_guarded.py records the layer at work: pass --safety=true and its artifacts")
    if cfg.anomalies is not None:
        cfg.env.anomalies = cfg.anomalies
    layer_cfg = layer_config(cfg)
    layer_cfg.max_episode_steps = cfg.env.episode_length
    detector, success_model = load_safety_artifacts(cfg, layer_cfg)
    base = PolicyActor.from_checkpoint(cfg.policy.pretrained_path, env=cfg.env, device=str(cfg.policy.device))
    layer = SafetyLayer.build(base.policy, base.pre, base.post, layer_cfg, detector, success_model)
    sys.argv = sys.argv[:1]  # RecordConfig reads --policy.path from the command line; the actor is given
    record_cfg = RecordConfig(root=args.root, n_episodes=args.n_episodes, seed=args.seed, repo_id=args.repo_id,
                              env=cfg.env)
    try:
        record(record_cfg, actor=GuardedActor(base, layer), source=f"guarded policy {cfg.policy.pretrained_path}")
    finally:
        layer.close()


if __name__ == "__main__":
    main()
