"""Shared fixtures for the safety-layer tests: a bowl-like robot layout (the scorer is brightness_scorer.py)."""

import pytest
import torch

from safety_layer.recovery.ladder import RobotLayoutConfig

torch.set_num_threads(1)


@pytest.fixture
def layout() -> RobotLayoutConfig:
    return RobotLayoutConfig(
        ee_pos_state_indices=[0, 1, 2], translation_action_indices=[0, 1, 2], gripper_action_index=6,
        action_dim=7, max_translation_per_step=0.03, fps=10.0,
        workspace_low=[0.25, -0.30, 0.10], workspace_high=[0.70, 0.30, 0.45],
    )
