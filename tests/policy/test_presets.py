"""The lerobot-train presets in safety_layer/configs/policy parse into the intended TrainPipelineConfig."""


import draccus
import pytest
from lerobot.configs.train import TrainPipelineConfig
from lerobot.utils.import_utils import register_third_party_plugins

from safety_layer.configs import preset_dir

PRESETS = preset_dir("policy")


@pytest.mark.parametrize(
    ("preset", "policy_type", "sizes"),
    [
        (
            "octo-cpu-small.yaml",
            "octo",
            {"dim_model": 128, "n_layers": 3, "chunk_size": 4, "diffusion_steps": 20},
        ),
        (
            "octo-small.yaml",
            "octo",
            {"dim_model": 384, "n_layers": 12, "n_heads": 6, "dim_feedforward": 1536},
        ),
        ("diffusion-cpu-small.yaml", "diffusion", {"pretrained_backbone_weights": None, "horizon": 16}),
        ("act-cpu-small.yaml", "act", {"pretrained_backbone_weights": None, "chunk_size": 20}),
    ],
)
def test_preset_parses(preset, policy_type, sizes):
    register_third_party_plugins()
    config = draccus.parse(TrainPipelineConfig, config_path=str(PRESETS / preset), args=[])
    assert config.policy.type == policy_type and config.policy.push_to_hub is False
    assert config.dataset.root is not None and config.wandb.enable is False
    for name, value in sizes.items():
        assert getattr(config.policy, name) == value, name


@pytest.mark.slow  # 200 env resets
def test_act_preset_trains_on_the_blue_bowl_episodes_only():
    from lerobot_env_bowl.env import BowlEnv

    register_third_party_plugins()
    config = draccus.parse(TrainPipelineConfig, config_path=str(PRESETS / "act-cpu-small.yaml"), args=[])
    # `bowl-record --n_episodes=200 --seed=0` resets episode i with seed i, so the env says which are blue.
    env = BowlEnv()
    try:
        blue = [seed for seed in range(200) if env.reset(seed=seed) and env.target_colour == "blue"]
    finally:
        env.close()
    assert config.dataset.episodes == blue
