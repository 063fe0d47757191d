"""safety-rollout's and the episode runner's arguments: lerobot-rollout's flags plus --safety.* and
--layer.<field>, and the checks that fail before any robot is connected."""

import numpy as np
import pytest
from policy_kit import save_tiny_act
from rollout_kit import IMAGE_SIZE

from safety_layer.layout import ActionSpace
from safety_layer.rollout.build import layer_config, load_artifacts
from safety_layer.rollout.cli import parse_config


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    return save_tiny_act(tmp_path_factory.mktemp("policy"), IMAGE_SIZE, np.zeros(8))


def args(policy, *extra):
    return ["--robot.type=bowl_sim", f"--policy.path={policy}", "--strategy.type=base", *extra]


def test_the_robot_types_preset_with_layer_overrides(policy):
    cfg = parse_config(args(policy, "--fps=10", "--layer.layout.fps=10", "--layer.envelope.max_step=[0.3,0.3,0.3,0.3,0.3,0.3,0.3]",
                            "--safety.ack_key=enter"))
    layer = layer_config(cfg)
    assert layer.layout.action_space == ActionSpace.ABSOLUTE_JOINT and layer.layout.fps == 10
    assert layer.envelope.max_step == [0.3] * 7 and cfg.safety.ack_key == "enter"


def test_a_preset_at_another_rate_is_refused_with_the_fix(policy):
    with pytest.raises(ValueError, match="--layer.layout.fps=10"):
        layer_config(parse_config(args(policy, "--fps=10")))


def test_missing_artifacts_are_named_before_any_hardware(policy, tmp_path):
    cfg = parse_config(args(policy))
    with pytest.raises(ValueError, match="--safety.detector.path"):
        load_artifacts(cfg, layer_config(cfg))
    cfg = parse_config(args(policy, f"--safety.detector.path={tmp_path}"))
    with pytest.raises(ValueError, match="--safety.success_model.path"):
        load_artifacts(cfg, layer_config(cfg))


def test_an_unknown_preset_names_the_shipped_ones(policy):
    with pytest.raises(FileNotFoundError, match="bowl_sim"):
        layer_config(parse_config(args(policy, "--safety.preset=no_such_robot")))
