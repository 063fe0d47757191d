"""Pre/post-processing pipelines of the Octo policy.

Preprocessor: rename -> add batch dim -> tokenise the instruction (MiniLM) -> device -> normalise.
The rename and device steps are LeRobot's own, because ``lerobot-eval`` overrides exactly those two
by name when it loads a checkpoint's preprocessor.
"""

from dataclasses import dataclass
from typing import Any

import torch
from lerobot.processor import (
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
    TokenizerProcessorStep,
)
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines

from .configuration_octo import OctoConfig
from .text_encoder import load_minilm_tokenizer


@ProcessorStepRegistry.register(name="octo_tokenizer_processor")
@dataclass
class OctoTokenizerProcessorStep(TokenizerProcessorStep):
    """Tokenises ``task`` with the packaged MiniLM tokenizer instead of a Hub download.

    Registered under its own name (the parent's registry name would reload as the Hub-based parent)
    and saved without a tokenizer name, so a checkpoint never records a machine-specific model
    folder; the tokenizer is re-resolved from the installed package on load.
    """

    max_length: int = 16
    padding_side: str = "right"

    def __post_init__(self):
        if self.tokenizer is None:
            self.tokenizer = load_minilm_tokenizer()
        super().__post_init__()

    def get_config(self) -> dict[str, Any]:
        config = super().get_config()
        config.pop("tokenizer_name", None)
        return config


def make_octo_pre_post_processors(
    config: OctoConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Build the Octo pipelines; the postprocessor unnormalises actions and moves them to the CPU."""
    steps = make_default_policy_processor_steps(config, dataset_stats)
    tokenizer = OctoTokenizerProcessorStep(max_length=config.language_max_length)
    return make_policy_processor_pipelines(
        input_steps=[
            steps.rename_observations,
            steps.add_batch_dim,
            tokenizer,
            steps.to_device,
            steps.normalize,
        ],
        output_steps=[steps.unnormalize, steps.to_cpu],
    )
