"""Checkpoints: save/load round-trip as lerobot-eval loads them, and a clear error on mismatch."""

import json

import pytest
import torch
from lerobot.policies.factory import make_pre_post_processors
from octo_fixtures import bowl_stats, make_config, raw_observation


def test_round_trip_gives_identical_actions_for_fixed_noise(tmp_path):
    from lerobot_policy_octo import OctoPolicy, make_octo_pre_post_processors

    torch.manual_seed(0)
    config = make_config()
    policy = OctoPolicy(config).eval()
    preprocessor, postprocessor = make_octo_pre_post_processors(config, bowl_stats())
    policy.save_pretrained(tmp_path)
    preprocessor.save_pretrained(tmp_path)
    postprocessor.save_pretrained(tmp_path)
    assert (tmp_path / "model.safetensors").is_file() and not list(tmp_path.glob("*.bin"))

    loaded = OctoPolicy.from_pretrained(tmp_path)
    # Exactly the overrides lerobot-eval passes (lerobot_eval.py); unused keys would raise.
    loaded_pre, loaded_post = make_pre_post_processors(
        loaded.config,
        pretrained_path=str(tmp_path),
        preprocessor_overrides={
            "device_processor": {"device": "cpu"},
            "rename_observations_processor": {"rename_map": {}},
        },
    )

    def actions(policy, pre, post):
        policy.reset()
        torch.manual_seed(123)
        return torch.stack([post(policy.select_action(pre(raw_observation(2, seed=s)))) for s in range(3)])

    torch.testing.assert_close(
        actions(loaded, loaded_pre, loaded_post), actions(policy, preprocessor, postprocessor)
    )


def test_mismatched_checkpoint_raises_clear_error(tmp_path):
    from lerobot_policy_octo import OctoPolicy
    from lerobot_policy_octo.modeling_octo import CheckpointMismatchError

    OctoPolicy(make_config()).save_pretrained(tmp_path)
    config_file = tmp_path / "config.json"
    saved = json.loads(config_file.read_text())
    config_file.write_text(json.dumps({**saved, "dim_model": 48, "n_heads": 4}))
    with pytest.raises(CheckpointMismatchError, match="dim_model"):
        OctoPolicy.from_pretrained(tmp_path)


def test_a_checkpoint_loads_with_config_overrides_validated_as_on_load(tmp_path):
    from lerobot_env_bowl.record import PolicyActor
    from lerobot_policy_octo import OctoPolicy, make_octo_pre_post_processors

    config = make_config()
    for saved in (OctoPolicy(config), *make_octo_pre_post_processors(config, bowl_stats())):
        saved.save_pretrained(tmp_path)
    actor = PolicyActor.from_checkpoint(tmp_path, overrides={"n_action_steps": 1})
    assert actor.policy.config.n_action_steps == 1 and config.n_action_steps != 1
    assert actor.policy.config.chunk_size == config.chunk_size  # the rest is the checkpoint's
    with pytest.raises(ValueError, match="n_action_steps"):
        PolicyActor.from_checkpoint(tmp_path, overrides={"n_action_steps": config.chunk_size + 1})
