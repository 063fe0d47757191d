"""`bowl-record`: episodes of the scripted expert or of any LeRobot policy -> a LeRobotDataset v3.

    bowl-record --root=datasets/bowl_expert --n_episodes=200 --seed=0
    bowl-record --root=datasets/bowl_policy_val --policy.path=outputs/octo/pretrained_model --anomalies=paper

Frame t holds observation t, the action taken from it, `next.success` after that action, and the
ground-truth anomaly label of observation t (`safety.*`, outside the policy namespaces). Per episode,
`meta/bowl_episodes.jsonl` keeps the seed, start pose, layout, anomaly and outcome; the start pose is
also the first frame's `observation.state`, so a success model can be fitted from the frames alone.
A failed write or Ctrl-C discards only the unfinished episode: the dataset stays valid.
"""


import json
import logging
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from lerobot.configs import parser
from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.video import RGBEncoderConfig
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.import_utils import register_third_party_plugins
from tqdm import tqdm

from lerobot_env_bowl.anomalies import AnomalySchedule
from lerobot_env_bowl.configuration_bowl import BowlEnvConfig
from lerobot_env_bowl.constants import ACTION_NAMES, CAMERAS, STATE_NAMES, SUCCESS_KEY
from lerobot_env_bowl.env import BowlEnv
from lerobot_env_bowl.expert import ScriptedExpert
from safety_layer.cli.input_errors import one_line_input_errors
from safety_layer.labels import (
    ANOMALY_KEY,
    ANOMALY_MASK_KNOWN_KEY,
    ANOMALY_TYPE_KEY,
    ANOMALY_TYPES_FILE,
    anomaly_mask_key,
)

EPISODES_FILE = "meta/bowl_episodes.jsonl"
log = logging.getLogger(__name__)


@dataclass
class RecordConfig:
    root: Path
    n_episodes: int = 10
    seed: int = 0
    repo_id: str = "local/bowl"
    # A trained LeRobot policy to record instead of the scripted expert (`--policy.path=DIR`).
    policy: PreTrainedConfig | None = None
    # Anomaly suite (e.g. `paper`, `all`, a YAML path) or comma-separated injector names.
    anomalies: str | None = None
    env: BowlEnvConfig = field(default_factory=BowlEnvConfig)
    resume: bool = False
    # Keep episodes that failed (needed to fit a success model); false keeps successes only.
    keep_failures: bool = True
    expert_noise: float = 1.0
    # Lossless by default: the anomaly detector is trained on these frames and deployed on raw camera
    # frames, and LeRobot's default lossy encoding (crf 30, yuv420p) shifts its nominal scores by more
    # than the gap to many anomalies (docs/decisions/0001-detector-recipe.md). `--video.crf=30
    # --video.pix_fmt=yuv420p` gives LeRobot's defaults, at about a tenth of the size.
    video: RGBEncoderConfig = field(default_factory=lambda: RGBEncoderConfig(vcodec="h264", pix_fmt="yuv444p", crf=0))
    device: str = "cpu"

    def __post_init__(self):
        self.check()
        policy_path = parser.get_path_arg("policy")
        if policy_path:
            check_local_checkpoint(policy_path)
            self.policy = PreTrainedConfig.from_pretrained(policy_path, cli_overrides=parser.get_cli_overrides("policy"))
            self.policy.pretrained_path = Path(policy_path)
        if self.anomalies is not None:
            self.env.anomalies = self.anomalies
        self.root = Path(self.root)

    @classmethod
    def __get_path_fields__(cls) -> list[str]:
        return ["policy"]

    def check(self) -> None:
        """Counts, ranges and the anomaly spec, before anything is built or recorded."""
        if isinstance(self.n_episodes, bool) or not isinstance(self.n_episodes, int) or self.n_episodes < 1:
            raise ValueError(f"--n_episodes={self.n_episodes!r}: record at least 1 episode")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"--seed={self.seed!r}: the first episode's seed is a whole number >= 0")
        if not (isinstance(self.expert_noise, int | float) and math.isfinite(self.expert_noise)
                and self.expert_noise >= 0):
            raise ValueError(f"--expert_noise={self.expert_noise!r}: a scale on the expert's noise, a number >= 0 "
                             "(0 for a noiseless expert)")
        if not self.repo_id or not isinstance(self.repo_id, str):
            raise ValueError(f"--repo_id={self.repo_id!r}: a dataset name such as local/bowl")
        self.env.check()
        try:
            AnomalySchedule.from_spec(self.anomalies if self.anomalies is not None else self.env.anomalies)
        except (ValueError, FileNotFoundError) as e:
            raise ValueError(f"--anomalies: {e}") from None


def check_local_checkpoint(policy_path: str | Path) -> None:
    """A policy is read from a local directory only: a path that is not one must not become a Hub download."""
    path = Path(policy_path)
    if not (path / "config.json").is_file():
        what = "does not exist" if not path.exists() else "has no config.json"
        raise ValueError(f"--policy.path={policy_path}: {path.resolve()} {what}; give the directory of a "
                         "saved policy (.../pretrained_model); policies are not downloaded")


def mask_features(image_size: int) -> dict:
    """The anomaly masks' features (`BowlEnv.anomaly_masks`): a uint8 (H, W) array per camera in the
    frames' table, where LeRobot keeps any numeric feature, and whether they are known
    (docs/decisions/0027-anomaly-maps.md)."""
    mask = {"dtype": "uint8", "shape": (image_size, image_size), "names": ["height", "width"]}
    return {**{anomaly_mask_key(cam): dict(mask) for cam in CAMERAS},
            ANOMALY_MASK_KNOWN_KEY: {"dtype": "bool", "shape": (1,), "names": None}}


def dataset_features(image_size: int, masks: bool = False) -> dict:
    """A bowl dataset's features; with `masks` (recordings with an anomaly suite) the anomaly masks too."""
    image = {"dtype": "video", "shape": (image_size, image_size, 3), "names": ["height", "width", "channels"]}
    return {
        **{f"observation.images.{cam}": dict(image) for cam in CAMERAS},
        "observation.state": {"dtype": "float32", "shape": (len(STATE_NAMES),), "names": STATE_NAMES},
        "action": {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": ACTION_NAMES},
        SUCCESS_KEY: {"dtype": "bool", "shape": (1,), "names": None},
        ANOMALY_KEY: {"dtype": "bool", "shape": (1,), "names": None},
        ANOMALY_TYPE_KEY: {"dtype": "int64", "shape": (1,), "names": None},
        **(mask_features(image_size) if masks else {}),
    }


class PolicyActor:
    """Runs a LeRobot policy on the raw env observation exactly as lerobot-eval's rollout does."""

    def __init__(self, cfg: RecordConfig):
        from lerobot.envs.factory import make_env_pre_post_processors
        from lerobot.policies.factory import make_policy, make_pre_post_processors

        cfg.policy.device = cfg.device
        self.policy = make_policy(cfg.policy, env_cfg=cfg.env)
        self.policy.eval()
        self.pre, self.post = make_pre_post_processors(
            cfg.policy, pretrained_path=cfg.policy.pretrained_path,
            preprocessor_overrides={"device_processor": {"device": cfg.device},
                                    "rename_observations_processor": {"rename_map": {}}},
        )
        self.env_pre, self.env_post = make_env_pre_post_processors(cfg.env, cfg.policy)

    @classmethod
    def from_checkpoint(cls, policy_path: str | Path, env: BowlEnvConfig | None = None,
                        device: str = "cpu", overrides: dict | None = None) -> "PolicyActor":
        """An actor for a saved policy (`.../pretrained_model`) outside the `bowl-record` command;
        `overrides` replaces fields of its config (as `--policy.KEY=VALUE` does), validated as on load."""
        register_third_party_plugins()
        cfg = RecordConfig.__new__(RecordConfig)  # only the fields PolicyActor reads
        cfg.env, cfg.device = env or BowlEnvConfig(), device
        cfg.policy = replace(PreTrainedConfig.from_pretrained(policy_path), **(overrides or {}))
        cfg.policy.pretrained_path = Path(policy_path)
        return cls(cfg)

    def reset(self) -> None:
        self.policy.reset()

    def lerobot_observation(self, observation: dict, task: str) -> dict:
        """One BowlEnv observation as the batch-1 LeRobot observation that the policy preprocessor takes
        (what lerobot-eval's rollout builds: `preprocess_observation`, the task, the env preprocessor)."""
        from lerobot.envs.utils import preprocess_observation

        batched = preprocess_observation({"pixels": {k: v[None] for k, v in observation["pixels"].items()},
                                          "agent_pos": observation["agent_pos"][None]})
        batched["task"] = [task]
        return self.env_pre(batched)

    @torch.no_grad()
    def act(self, observation: dict, task: str) -> np.ndarray:
        obs = self.pre(self.lerobot_observation(observation, task))
        action = self.post(self.policy.select_action(obs))
        action = self.env_post({"action": action})["action"]
        return action[0].cpu().numpy()


def check_root(cfg: RecordConfig) -> None:
    """A new root, or with --resume=true a local dataset to append to: LeRobot would otherwise look a
    root without a dataset in it up on the Hub (and offline, fail with a long traceback)."""
    if not cfg.root.exists():
        return
    if not cfg.resume:
        raise FileExistsError(f"{cfg.root} already exists; pass --resume=true to append episodes to it, "
                              "or choose a new --root")
    if not (cfg.root / "meta" / "info.json").is_file():
        raise FileNotFoundError(f"--root={cfg.root} exists but holds no LeRobotDataset (no meta/info.json) to "
                                "resume; choose a new --root, or the root of a dataset bowl-record wrote")


def _open_dataset(cfg: RecordConfig, masks: bool) -> tuple[LeRobotDataset, list[str], int]:
    types_path = cfg.root / ANOMALY_TYPES_FILE
    if cfg.root.exists():  # a dataset to resume (`check_root`); it keeps its own choice of masks
        ds = LeRobotDataset.resume(cfg.repo_id, root=cfg.root, rgb_encoder=cfg.video)
        expected = dataset_features(cfg.env.image_size)
        missing = [k for k in expected if k not in ds.meta.features]
        if missing:
            raise ValueError(f"{cfg.root} is not a bowl dataset (missing features {missing}); use a new --root")
        types = json.loads(types_path.read_text()) if types_path.exists() else []
        return ds, types, ds.meta.total_episodes
    ds = LeRobotDataset.create(cfg.repo_id, fps=cfg.env.fps, features=dataset_features(cfg.env.image_size, masks),
                               root=cfg.root, robot_type="franka_panda", use_videos=True,
                               rgb_encoder=cfg.video)
    return ds, [], 0


def frame_masks(scene_env: BowlEnv) -> dict[str, np.ndarray]:
    """The current observation's anomaly masks as the dataset's mask features (zeros, not known, where the
    active injector cannot localise its anomaly)."""
    masks = scene_env.anomaly_masks()
    hw = (scene_env.image_size, scene_env.image_size)
    return {**{anomaly_mask_key(cam): (np.zeros(hw, np.uint8) if masks is None else masks[cam].astype(np.uint8))
               for cam in CAMERAS},
            ANOMALY_MASK_KNOWN_KEY: np.array([masks is not None])}


def record_episode(env: BowlEnv, actor, seed: int, anomaly_types: list[str],
                   masks: bool = False) -> tuple[list[dict], dict]:
    """Runs one episode; returns its frames (not yet written) and its metadata; with `masks`, each frame
    holds its anomaly masks."""
    obs, info = env.reset(seed=seed)
    scene_env = env.unwrapped
    actor.reset()
    frames = []
    for _ in range(env.spec.max_episode_steps if env.spec else 200):
        action = actor.act(obs, scene_env.task_description).astype(np.float32)
        label = info["anomaly_type"]
        if label and label not in anomaly_types:
            anomaly_types.append(label)
        frame = {f"observation.images.{cam}": obs["pixels"][cam] for cam in CAMERAS}
        frame |= {
            "observation.state": obs["agent_pos"].astype(np.float32),
            "action": action,
            ANOMALY_KEY: np.array([info["anomaly"]]),
            ANOMALY_TYPE_KEY: np.array([anomaly_types.index(label) + 1 if label else 0], dtype=np.int64),
            "task": scene_env.task_description,
        }
        if masks:
            frame |= frame_masks(scene_env)
        obs, _, terminated, truncated, info = env.step(action)
        frame[SUCCESS_KEY] = np.array([info["is_success"]])
        frames.append(frame)
        if terminated or truncated:
            break
    inj = scene_env.schedule.current
    meta = {
        "seed": seed,
        "task": scene_env.task_description,
        "target_colour": scene_env.target_colour,
        "start_pos": scene_env.start_pos.tolist(),
        "start_yaw": float(scene_env.start_yaw),
        "bowl_layout": {c: p.tolist() for c, p in scene_env.bowl_layout.items()},
        "anomaly": None if inj is None else {"type": inj.name, "onset_s": inj.onset_s, "duration_s": inj.duration_s},
        "outcome": info["outcome"] or "timeout",
        "success": bool(info["is_success"]),
        "length": len(frames),
    }
    return frames, meta


class ExpertActor:
    def __init__(self, env: BowlEnv, noise: float):
        self.env, self.noise = env, noise
        self.expert: ScriptedExpert | None = None
        self._episode_seed = 0

    def seed(self, seed: int) -> None:
        self._episode_seed = seed

    def reset(self) -> None:
        self.expert = ScriptedExpert(self.env.unwrapped, seed=self._episode_seed + 7919, noise=self.noise)

    def act(self, observation: dict, task: str) -> np.ndarray:
        return self.expert.act(observation)


def write_episodes(cfg: RecordConfig, ds: LeRobotDataset, env, episode: Callable[[int], tuple[list[dict], dict]],
                   anomaly_types: list[str], start_index: int, created: bool, source: str,
                   episodes_file: str = EPISODES_FILE) -> None:
    """Runs `cfg.n_episodes` episodes (`episode(seed)` -> frames and metadata) into `ds`, keeping failures
    only with `--keep_failures`, each episode's metadata a JSON line of `episodes_file`. A failed write
    discards only the unfinished episode; a root this call created and left empty is removed. Shared by
    every scene's recorder."""
    n_success = n_saved = 0
    bar = tqdm(range(cfg.n_episodes), desc=f"recording {source}", unit="ep")
    try:
        for i in bar:
            frames, meta = episode(cfg.seed + start_index + i)
            n_success += meta["success"]
            if meta["success"] or cfg.keep_failures:
                try:
                    for frame in frames:
                        ds.add_frame(frame)
                    ds.save_episode()
                except BaseException:
                    ds.clear_episode_buffer()
                    raise
                meta["episode_index"] = ds.meta.total_episodes - 1
                with open(cfg.root / episodes_file, "a") as f:
                    f.write(json.dumps(meta) + "\n")
                (cfg.root / ANOMALY_TYPES_FILE).write_text(json.dumps(anomaly_types))
                n_saved += 1
            bar.set_postfix(success=f"{n_success / (i + 1):.0%}", saved=n_saved)
    finally:
        ds.finalize()
        env.close()
        if created and ds.meta.total_episodes == 0:
            shutil.rmtree(cfg.root)  # nothing was written: leave no half-made root behind
    print(f"{source}: {n_success}/{cfg.n_episodes} successful; {n_saved} episodes written to {cfg.root} "
          f"({ds.meta.total_episodes} in total)")


def record(cfg: RecordConfig, actor=None, source: str | None = None) -> Path:
    """Records `cfg.n_episodes` episodes of `actor` (default: `--policy.path`'s policy, else the scripted
    expert). An actor has `reset()` and `act(observation, task)`, and `seed(episode_seed)` if it needs
    each episode's seed; `source` names it in the progress bar and summary."""
    import gymnasium as gym

    cfg.check()
    check_root(cfg)
    env = gym.make(cfg.env.gym_id, disable_env_checker=True, **cfg.env.gym_kwargs)
    if actor is None:
        actor = PolicyActor(cfg) if cfg.policy is not None else ExpertActor(env, cfg.expert_noise)
    created = not cfg.root.exists()
    ds, anomaly_types, start_index = _open_dataset(cfg, masks=bool(env.unwrapped.schedule.injectors))
    masks = ANOMALY_MASK_KNOWN_KEY in ds.meta.features
    source = source or (f"policy {cfg.policy.pretrained_path}" if cfg.policy is not None else "scripted expert")
    def episode(seed: int) -> tuple[list[dict], dict]:
        if hasattr(actor, "seed"):
            actor.seed(seed)
        return record_episode(env, actor, seed, anomaly_types, masks)

    write_episodes(cfg, ds, env, episode, anomaly_types, start_index, created, source)
    return cfg.root


@parser.wrap()
def record_main(cfg: RecordConfig) -> Path:
    try:
        check_root(cfg)
    except OSError as e:
        raise SystemExit(f"bowl-record: error: {e}") from None
    return record(cfg)


def main() -> None:
    logging.basicConfig(level=logging.INFO)
    import av

    av.logging.set_level(av.logging.ERROR)  # PyAV's per-file muxer notes would drown the progress bar
    register_third_party_plugins()
    with one_line_input_errors("bowl-record"):
        record_main()


if __name__ == "__main__":
    main()
