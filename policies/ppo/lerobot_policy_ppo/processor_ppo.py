"""Pre/post-processing pipelines of the PPO policy: LeRobot's rename, batch and device steps only.

The observation statistics are buffers of the policy itself (docs/decisions/0023-ppo-policy.md), so no
normaliser step is needed; the rename and device steps are kept because lerobot-eval and safety-eval
override exactly those two by name when they load a checkpoint's preprocessor.
"""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines

from .configuration_ppo import PPOConfig


def make_ppo_pre_post_processors(
    config: PPOConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Rename -> add batch dim -> device; the postprocessor moves the action to the CPU."""
    steps = make_default_policy_processor_steps(config, dataset_stats)
    return make_policy_processor_pipelines(
        input_steps=[steps.rename_observations, steps.add_batch_dim, steps.to_device],
        output_steps=[steps.to_cpu],
    )
