"""PPOConfig and PPOPolicy: config round trip, LeRobot's factory, parity with SB3, save/load without pickle."""

import json

import numpy as np
import pytest
import torch
from lerobot.configs import PreTrainedConfig
from lerobot.policies.factory import (
    get_policy_class,
    make_policy,
    make_policy_config,
    make_pre_post_processors,
)
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot_policy_ppo import PPOConfig, PPOPolicy
from lerobot_policy_ppo.modeling_ppo import CheckpointMismatchError, env_action
from lerobot_policy_ppo.train import save_checkpoint
from ppo_fixtures import make_config, sb3_model_with_statistics, toy_features
from ppo_toy_env import ToyReachEnvConfig


def trained_like_policy() -> tuple[PPOPolicy, object, object]:
    """A PPOPolicy holding an SB3 net and non-trivial observation statistics."""
    config = make_config()
    model, venv = sb3_model_with_statistics(config)
    policy = PPOPolicy(config)
    policy.load_from_sb3(model.policy, venv.obs_rms)
    return policy.eval(), model, venv


def toy_batch(n: int, seed: int = 0) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(seed)
    return {OBS_STATE: torch.as_tensor(rng.uniform(-1, 1, (n, 2)), dtype=torch.float32),
            OBS_ENV_STATE: torch.as_tensor(rng.uniform(-1, 1, (n, 2)), dtype=torch.float32)}


def test_config_round_trip(tmp_path):
    config = make_config(pi_layers=[8, 4], activation="relu", log_std_init=-0.7, clip_observations=5.0)
    config._save_pretrained(tmp_path)
    loaded = PreTrainedConfig.from_pretrained(tmp_path)
    assert isinstance(loaded, PPOConfig)
    for name in ("observation_keys", "pi_layers", "vf_layers", "activation", "log_std_init", "clip_observations",
                 "action_low", "action_high", "normalize_observations"):
        assert getattr(loaded, name) == getattr(config, name), name
    assert loaded.input_features == config.input_features and loaded.output_features == config.output_features


@pytest.mark.parametrize(("overrides", "message"), [
    ({"activation": "gelu"}, "activation"),
    ({"action_low": [-1.0]}, "same length"),
    ({"action_low": [2.0, -1.0]}, "must not exceed"),
])
def test_config_rejects_bad_values(overrides, message):
    with pytest.raises(ValueError, match=message):
        make_config(**overrides)


def test_policy_names_a_missing_observation_key():
    with pytest.raises(ValueError, match="observation.velocity"):
        PPOPolicy(make_config(observation_keys=[OBS_STATE, "observation.velocity"]))


def test_a_supervised_training_step_is_refused_with_the_command_that_trains_it():
    with pytest.raises(TypeError, match="ppo-train"):
        PPOPolicy(make_config()).forward({})


def test_factory_finds_ppo_and_its_processors():
    register_third_party_plugins()
    inputs, outputs = toy_features()
    config = make_policy_config("ppo", input_features=inputs, output_features=outputs, action_low=[-1.0, -1.0],
                                action_high=[1.0, 1.0], device="cpu")
    assert isinstance(config, PPOConfig) and get_policy_class("ppo") is PPOPolicy
    preprocessor, postprocessor = make_pre_post_processors(config)
    names = [step.get_config().get("device") for step in preprocessor.steps]
    assert "cpu" in names and len(postprocessor.steps) == 1


def test_select_action_matches_sb3_deterministic_predict():
    policy, model, venv = trained_like_policy()
    batch = toy_batch(5)
    raw = torch.cat([batch[OBS_STATE], batch[OBS_ENV_STATE]], dim=-1).numpy()
    network_action, _ = model.predict(venv.normalize_obs(raw), deterministic=True)
    expected = env_action(torch.as_tensor(network_action), policy.config).numpy()
    np.testing.assert_allclose(policy.select_action(batch).numpy(), expected, atol=1e-5)
    # The statistics matter: without them the action differs.
    unnormalised = PPOPolicy(make_config(normalize_observations=False))
    unnormalised.actor_critic.load_state_dict(model.policy.state_dict())
    assert not np.allclose(unnormalised.select_action(batch).numpy(), expected, atol=1e-3)


def test_actions_are_clipped_to_the_action_bounds():
    policy, _, _ = trained_like_policy()
    with torch.no_grad():
        policy.actor_critic.action_net.bias.fill_(50.0)
    action = policy.select_action(toy_batch(4))
    assert torch.all(action == 1.0)


def test_env_action_maps_the_unit_box_onto_the_bounds_and_fixes_the_rest():
    config = make_config(action_low=[-0.03, 0.0], action_high=[0.03, 1.0], controlled_action_indices=[1],
                         fixed_action_value=0.0)
    actions = env_action(torch.tensor([[-1.0], [0.0], [1.0], [7.0]]), config)
    torch.testing.assert_close(actions, torch.tensor([[0.0, 0.0], [0.0, 0.5], [0.0, 1.0], [0.0, 1.0]]))
    full = env_action(torch.tensor([[-1.0, 1.0], [0.5, -0.5]]), make_config(action_low=[-0.03, 0.0],
                                                                             action_high=[0.03, 1.0]))
    torch.testing.assert_close(full, torch.tensor([[-0.03, 1.0], [0.015, 0.25]]))


def test_controlled_action_indices_are_checked():
    with pytest.raises(ValueError, match="controlled_action_indices"):
        PPOPolicy(make_config(controlled_action_indices=[0, 5]))


def test_saved_checkpoint_loads_through_make_policy_with_identical_actions(tmp_path):
    policy, _, _ = trained_like_policy()
    save_checkpoint(policy, tmp_path)
    assert {p.suffix for p in tmp_path.iterdir()} == {".json", ".safetensors"}  # no pickle, no SB3 zip

    register_third_party_plugins()
    config = PreTrainedConfig.from_pretrained(tmp_path)
    config.pretrained_path = tmp_path
    loaded = make_policy(config, env_cfg=ToyReachEnvConfig())   # what safety-eval and lerobot-eval call
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=config, pretrained_path=str(tmp_path),
        preprocessor_overrides={"device_processor": {"device": "cpu"},
                                "rename_observations_processor": {"rename_map": {}}})
    batch = toy_batch(1, seed=3)
    action = postprocessor(loaded.select_action(preprocessor(dict(batch))))
    torch.testing.assert_close(action, policy.select_action(batch))
    torch.testing.assert_close(loaded.observation_mean, policy.observation_mean)
    assert not torch.allclose(loaded.observation_mean, torch.zeros(4))


def test_checkpoint_with_edited_layers_is_refused(tmp_path):
    policy, _, _ = trained_like_policy()
    save_checkpoint(policy, tmp_path)
    config = json.loads((tmp_path / "config.json").read_text())
    config["pi_layers"] = [32, 16]
    (tmp_path / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointMismatchError, match="pi_layers|shape mismatches"):
        PPOPolicy.from_pretrained(tmp_path)


def test_predict_action_chunk_is_one_step():
    policy, _, _ = trained_like_policy()
    batch = toy_batch(2)
    chunk = policy.predict_action_chunk(batch)
    assert chunk.shape == (2, 1, 2) and torch.equal(chunk[:, 0], policy.select_action(batch))
    assert ACTION in policy.config.output_features
