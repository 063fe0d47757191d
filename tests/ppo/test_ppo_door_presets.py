"""The door presets: ppo-train's recipe parses onto the door env, the layer preset fits the door env."""

import draccus
import numpy as np
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot_env_door import DoorEnvConfig
from lerobot_env_door.layout import START_HIGH, START_LOW
from lerobot_env_door.scene import FINGER_OPEN
from lerobot_policy_ppo.state_env import make_raw_env, observation_dim
from lerobot_policy_ppo.train import TrainPPOConfig

from safety_layer.configs import resolve_preset_path
from safety_layer.evaluation.preset import resolve_preset


def test_ppo_door_preset_parses_onto_the_state_only_door_env():
    register_third_party_plugins()
    cfg = draccus.parse(TrainPPOConfig, config_path=str(resolve_preset_path("policy", "ppo-door.yaml")), args=[])
    assert isinstance(cfg.env, DoorEnvConfig) and cfg.env.obs_type == "state"
    assert observation_dim(cfg.env, cfg.policy.observation_keys) == 17
    assert cfg.max_train_s is not None and cfg.max_train_s <= 30 * 60


def test_door_layer_preset_matches_the_door_env():
    layer = resolve_preset("door")
    env = make_raw_env(DoorEnvConfig(obs_type="state"))
    try:
        observation, _ = env.reset(seed=0)
        low, high = env.action_space.low, env.action_space.high
    finally:
        env.close()
    layout, envelope = layer.layout, layer.envelope
    # The gripper starts open (both fingers at FINGER_OPEN), so the filter must too (0030).
    assert observation["agent_pos"][6] >= 1.9 * FINGER_OPEN
    assert layer.gripper.start_command >= layer.gripper.open_threshold
    assert layout.action_dim == low.shape[0] and layout.state_dim == observation["agent_pos"].shape[0]
    assert high[layout.gripper_action_index] == envelope.gripper_high
    motion = layout.motion_indices
    # The envelope lies outside the env's own clip, so nominal actions are never clamped (0019).
    assert np.all(np.asarray(envelope.max_step) > high[motion])
    assert layout.max_translation_per_step == high[layout.translation_action_indices[0]]
    # Recovery targets may reach every start pose.
    assert np.all(np.asarray(layout.workspace_low) <= START_LOW) and np.all(layout.workspace_high >= START_HIGH)
