"""`door-record`: episodes of the door's scripted expert or of any LeRobot policy -> a LeRobotDataset v3.

    door-record --root=datasets/door_expert --n_episodes=40 --seed=0
    door-record --root=datasets/door_paper --n_episodes=40 --seed=10000 --anomalies=paper
    door-record --root=datasets/door_ppo --policy.path=outputs/ppo/pretrained_model

The bowl recorder's config, checks, policy actor and error handling, with the door's features (the
handle estimate as `observation.environment_state`) and its per-episode metadata in
`meta/door_episodes.jsonl` (seed, layout, anomaly, outcome). Labels are the same keys
(`safety_layer.labels`), the anomaly types' names in `meta/bowl_anomaly_types.json` as for the bowl.
"""

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from lerobot.configs import parser
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot_env_bowl.record import PolicyActor, RecordConfig, check_root, write_episodes

from lerobot_env_door.anomalies import door_schedule
from lerobot_env_door.configuration_door import DoorEnvConfig
from lerobot_env_door.constants import (
    ACTION_NAMES,
    CAMERAS,
    ENV_STATE_NAMES,
    STATE_NAMES,
    SUCCESS_KEY,
)
from lerobot_env_door.expert import ScriptedExpert
from safety_layer.cli.input_errors import one_line_input_errors
from safety_layer.labels import ANOMALY_KEY, ANOMALY_TYPE_KEY, ANOMALY_TYPES_FILE

EPISODES_FILE = "meta/door_episodes.jsonl"
log = logging.getLogger(__name__)


@dataclass
class DoorRecordConfig(RecordConfig):
    repo_id: str = "local/door"
    env: DoorEnvConfig = field(default_factory=DoorEnvConfig)

    def check(self) -> None:
        if self.env.obs_type != "pixels_agent_pos":
            raise ValueError(f"--env.obs_type={self.env.obs_type!r}: a dataset records the cameras; use "
                             "pixels_agent_pos")
        # The bowl's checks, but not its suite lookup (door suite names are not the bowl's).
        anomalies, env_anomalies = self.anomalies, self.env.anomalies
        self.anomalies = self.env.anomalies = None
        try:
            super().check()
        finally:
            self.anomalies, self.env.anomalies = anomalies, env_anomalies
        try:
            door_schedule(self.anomalies if self.anomalies is not None else self.env.anomalies)
        except (ValueError, FileNotFoundError) as e:
            raise ValueError(f"--anomalies: {e}") from None


def dataset_features(image_size: int) -> dict:
    image = {"dtype": "video", "shape": (image_size, image_size, 3), "names": ["height", "width", "channels"]}
    flag = {"dtype": "bool", "shape": (1,), "names": None}
    return {
        **{f"observation.images.{cam}": dict(image) for cam in CAMERAS},
        "observation.state": {"dtype": "float32", "shape": (len(STATE_NAMES),), "names": STATE_NAMES},
        "observation.environment_state": {"dtype": "float32", "shape": (len(ENV_STATE_NAMES),),
                                          "names": ENV_STATE_NAMES},
        "action": {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": ACTION_NAMES},
        SUCCESS_KEY: dict(flag),
        ANOMALY_KEY: dict(flag),
        ANOMALY_TYPE_KEY: {"dtype": "int64", "shape": (1,), "names": None},
    }


class DoorPolicyActor(PolicyActor):
    """The bowl's policy actor, handing the policy the handle estimate too."""

    def lerobot_observation(self, observation: dict, task: str) -> dict:
        from lerobot.envs.utils import preprocess_observation

        batched = preprocess_observation({"pixels": {k: v[None] for k, v in observation["pixels"].items()},
                                          "agent_pos": observation["agent_pos"][None],
                                          "environment_state": observation["environment_state"][None]})
        batched["task"] = [task]
        return self.env_pre(batched)


class ExpertActor:
    def __init__(self, noise: float):
        self.noise, self._episode_seed = noise, 0

    def seed(self, seed: int) -> None:
        self._episode_seed = seed

    def reset(self) -> None:
        self.expert = ScriptedExpert(seed=self._episode_seed + 7919, noise=self.noise)

    def act(self, observation: dict, task: str) -> np.ndarray:
        return self.expert.act(observation)


def record_episode(env, actor, seed: int, anomaly_types: list[str]) -> tuple[list[dict], dict]:
    """Runs one episode; returns its frames (not yet written) and its metadata."""
    obs, info = env.reset(seed=seed)
    door_env = env.unwrapped
    actor.reset()
    frames = []
    while True:
        action = np.asarray(actor.act(obs, door_env.task_description), np.float32)
        label = info["anomaly_type"]
        if label and label not in anomaly_types:
            anomaly_types.append(label)
        frame = {f"observation.images.{cam}": obs["pixels"][cam] for cam in CAMERAS} | {
            "observation.state": obs["agent_pos"], "observation.environment_state": obs["environment_state"],
            "action": action, ANOMALY_KEY: np.array([info["anomaly"]]),
            ANOMALY_TYPE_KEY: np.array([anomaly_types.index(label) + 1 if label else 0], dtype=np.int64),
            "task": door_env.task_description}
        obs, _, terminated, truncated, info = env.step(action)
        frame[SUCCESS_KEY] = np.array([info["is_success"]])
        frames.append(frame)
        if terminated or truncated:
            break
    inj = door_env.schedule.current
    meta = {"seed": seed, "task": door_env.task_description, "layout": door_env.layout.as_dict(),
            "anomaly": None if inj is None else {"type": inj.name, "onset_s": inj.onset_s, "duration_s": inj.duration_s},
            "outcome": info["outcome"], "success": bool(info["is_success"]), "length": len(frames)}
    return frames, meta


def _open_dataset(cfg: DoorRecordConfig) -> tuple[LeRobotDataset, list[str], int]:
    features = dataset_features(cfg.env.image_size)
    if cfg.root.exists():  # a dataset to resume (`check_root`)
        ds = LeRobotDataset.resume(cfg.repo_id, root=cfg.root, rgb_encoder=cfg.video)
        missing = [k for k in features if k not in ds.meta.features]
        if missing:
            raise ValueError(f"{cfg.root} is not a door dataset (missing features {missing}); use a new --root")
        types_path = cfg.root / ANOMALY_TYPES_FILE
        return ds, json.loads(types_path.read_text()) if types_path.exists() else [], ds.meta.total_episodes
    ds = LeRobotDataset.create(cfg.repo_id, fps=cfg.env.fps, features=features, root=cfg.root,
                               robot_type="franka_panda", use_videos=True, rgb_encoder=cfg.video)
    return ds, [], 0


def record(cfg: DoorRecordConfig, actor=None) -> Path:
    """Records `cfg.n_episodes` episodes of `actor` (default: `--policy.path`'s policy, else the expert),
    as the bowl's `record` does."""
    import gymnasium as gym

    cfg.check()
    check_root(cfg)
    env = gym.make(cfg.env.gym_id, disable_env_checker=True, **cfg.env.gym_kwargs)
    actor = actor or (DoorPolicyActor(cfg) if cfg.policy is not None else ExpertActor(cfg.expert_noise))
    created = not cfg.root.exists()
    ds, anomaly_types, start_index = _open_dataset(cfg)

    def episode(seed: int) -> tuple[list[dict], dict]:
        if isinstance(actor, ExpertActor):
            actor.seed(seed)
        return record_episode(env, actor, seed, anomaly_types)

    source = f"policy {cfg.policy.pretrained_path}" if cfg.policy is not None else "scripted expert"
    write_episodes(cfg, ds, env, episode, anomaly_types, start_index, created, source, EPISODES_FILE)
    return cfg.root


@parser.wrap()
def record_main(cfg: DoorRecordConfig) -> Path:
    try:
        check_root(cfg)
    except OSError as e:
        raise SystemExit(f"door-record: error: {e}") from None
    return record(cfg)


def main() -> None:
    logging.basicConfig(level=logging.INFO)
    register_third_party_plugins()
    with one_line_input_errors("door-record"):
        record_main()


if __name__ == "__main__":
    main()
