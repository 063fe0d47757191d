"""Octo test helpers: configs on the bowl data contract and synthetic batches."""

import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_STATE

from safety_layer.labels import ANOMALY_KEY, ANOMALY_TYPE_KEY

WRIST, SCENE = "observation.images.wrist", "observation.images.scene"
STATE_DIM, ACTION_DIM, IMAGE_SHAPE = 14, 7, (3, 128, 128)
TASKS = [
    "Put the apple in the red bowl.",
    "Put the apple in the green bowl.",
    "Put the apple in the blue bowl.",
]

# Small enough that every fast test builds and runs a policy in well under a second.
TINY = {
    "dim_model": 32,
    "n_layers": 2,
    "n_heads": 2,
    "dim_feedforward": 64,
    "stem_features": (8, 8, 16, 16),
    "head_hidden_dim": 32,
    "head_num_blocks": 1,
    "device": "cpu",
}


def bowl_features() -> tuple[dict[str, PolicyFeature], dict[str, PolicyFeature]]:
    inputs = {
        WRIST: PolicyFeature(type=FeatureType.VISUAL, shape=IMAGE_SHAPE),
        SCENE: PolicyFeature(type=FeatureType.VISUAL, shape=IMAGE_SHAPE),
        OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
    }
    return inputs, {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))}


def make_config(**overrides):
    from lerobot_policy_octo import OctoConfig

    inputs, outputs = bowl_features()
    return OctoConfig(input_features=inputs, output_features=outputs, **{**TINY, **overrides})


def bowl_stats() -> dict[str, dict[str, torch.Tensor]]:
    low = torch.tensor([-0.03] * 3 + [-0.15] * 3 + [0.0])
    return {
        OBS_STATE: {"min": -torch.ones(STATE_DIM), "max": torch.ones(STATE_DIM)},
        ACTION: {"min": low, "max": -low.clamp(max=0) + torch.tensor([0.0] * 6 + [1.0])},
    }


def raw_observation(batch_size: int, tasks: list[str] | None = None, seed: int = 0) -> dict:
    """One env step's observation as lerobot-eval hands it to the preprocessor."""
    generator = torch.Generator().manual_seed(seed)
    return {
        WRIST: torch.rand(batch_size, *IMAGE_SHAPE, generator=generator),
        SCENE: torch.rand(batch_size, *IMAGE_SHAPE, generator=generator),
        OBS_STATE: torch.rand(batch_size, STATE_DIM, generator=generator) * 2 - 1,
        "task": tasks or [TASKS[i % len(TASKS)] for i in range(batch_size)],
    }


def raw_training_batch(config, batch_size: int, seed: int = 0) -> dict:
    """A dataloader batch with the policy's delta indices: windowed observations and action chunks."""
    generator = torch.Generator().manual_seed(seed)
    window, n_actions = len(config.observation_delta_indices), len(config.action_delta_indices)
    pad = torch.zeros(batch_size, window, dtype=torch.bool)
    pad[0, 0] = True  # first frame of an episode: no previous observation
    action_pad = torch.zeros(batch_size, n_actions, dtype=torch.bool)
    action_pad[1, -1] = True  # end of an episode
    return {
        WRIST: torch.rand(batch_size, window, *IMAGE_SHAPE, generator=generator),
        SCENE: torch.rand(batch_size, window, *IMAGE_SHAPE, generator=generator),
        OBS_STATE: torch.rand(batch_size, window, STATE_DIM, generator=generator) * 2 - 1,
        f"{WRIST}_is_pad": pad,
        ACTION: (torch.rand(batch_size, n_actions, ACTION_DIM, generator=generator) * 2 - 1) * 0.03,
        f"{ACTION}_is_pad": action_pad,
        "task": [TASKS[i % len(TASKS)] for i in range(batch_size)],
    }


def make_bowl_dataset(root, n_episodes: int = 3, frames: int = 8, use_videos: bool = True):
    """A tiny LeRobotDataset v3 with the bowl recorder's features; scene colour hints at the target."""
    import numpy as np
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    image = {
        "dtype": "video" if use_videos else "image",
        "shape": (128, 128, 3),
        "names": ["height", "width", "channels"],
    }
    features = {
        WRIST: image,
        SCENE: image,
        OBS_STATE: {"dtype": "float32", "shape": (STATE_DIM,), "names": None},
        ACTION: {"dtype": "float32", "shape": (ACTION_DIM,), "names": None},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
        ANOMALY_KEY: {"dtype": "bool", "shape": (1,), "names": None},
        ANOMALY_TYPE_KEY: {"dtype": "int64", "shape": (1,), "names": None},
    }
    dataset = LeRobotDataset.create(
        "local/octo_test", fps=10, features=features, root=root, use_videos=use_videos
    )
    rng = np.random.default_rng(0)
    for episode in range(n_episodes):
        task = TASKS[episode % len(TASKS)]
        for frame in range(frames):
            colour = np.zeros((128, 128, 3), dtype=np.uint8)
            colour[..., episode % 3] = 200
            dataset.add_frame(
                {
                    WRIST: rng.integers(0, 255, (128, 128, 3), dtype=np.uint8),
                    SCENE: colour,
                    OBS_STATE: rng.uniform(-1, 1, STATE_DIM).astype(np.float32),
                    ACTION: np.concatenate(
                        [
                            rng.uniform(-0.03, 0.03, 3),
                            rng.uniform(-0.15, 0.15, 3),
                            [float(frame < frames // 2)],
                        ]
                    ).astype(np.float32),
                    "next.success": np.array([frame == frames - 1]),
                    ANOMALY_KEY: np.array([False]),
                    ANOMALY_TYPE_KEY: np.array([0]),
                    "task": task,
                }
            )
        dataset.save_episode()
    dataset.finalize()
    return dataset
