"""A tiny randomly initialised LeRobot ACT policy for the simulated robot, saved like a trained
checkpoint, so `lerobot-rollout` and `safety-rollout` load it by `--policy.path` without any training.
Its normalisation statistics centre its actions on a start configuration, so it drives near there."""

from pathlib import Path

import numpy as np
import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.policies import make_pre_post_processors
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot_robot_bowl_sim import MOTOR_KEYS


def save_tiny_act(directory: Path, image_size: int, centre: np.ndarray) -> Path:
    """`centre`: the joints and gripper its actions and state are normalised around."""
    torch.manual_seed(0)
    dim = len(MOTOR_KEYS)
    config = ACTConfig(
        device="cpu", push_to_hub=False, pretrained_backbone_weights=None, use_vae=False,
        dim_model=32, n_heads=2, dim_feedforward=64, n_encoder_layers=1, n_decoder_layers=1,
        chunk_size=5, n_action_steps=5,
        input_features={"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(dim,)),
                        "observation.images.wrist": PolicyFeature(type=FeatureType.VISUAL,
                                                                  shape=(3, image_size, image_size))},
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(dim,))},
    )
    centre = torch.as_tensor(centre, dtype=torch.float32)
    spread = torch.full((dim,), 0.01)
    stats = {"observation.state": {"mean": centre, "std": torch.ones(dim)},
             "action": {"mean": centre, "std": spread},
             "observation.images.wrist": {"mean": torch.full((3, 1, 1), 0.5), "std": torch.full((3, 1, 1), 0.25)}}
    policy = ACTPolicy(config)
    policy.save_pretrained(directory)
    for pipeline in make_pre_post_processors(config, dataset_stats=stats):
        pipeline.save_pretrained(directory)
    return directory
