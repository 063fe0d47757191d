"""Faults caught before the first step: a bad layout, envelope or success model fails `SafetyLayer.build`
(or the preset's parse) with an error naming the field or file and the fix, not mid-episode."""

import json
from dataclasses import asdict, replace

import numpy as np
import pytest
import yaml
from fault_kit import LAYOUT, FaultScorer, make_fault_layer

from safety_layer.envelope import EnvelopeConfig
from safety_layer.evaluation.preset import resolve_preset
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.layout import RobotLayoutConfig
from safety_layer.monitor import SafetyMonitor
from safety_layer.recovery.ladder import RecoveryConfig
from safety_layer.recovery.success_model import SuccessModel

BAD_LAYOUTS = {
    "gripper index past action_dim": (dict(gripper_action_index=9), r"layout.gripper_action_index: \[9\] out of range"),
    "translation index past action_dim": (dict(translation_action_indices=[0, 1, 7]), "translation_action_indices"),
    "gripper among the translations": (dict(translation_action_indices=[0, 1, 3]), "holds the gripper index"),
    "repeated translation index": (dict(translation_action_indices=[0, 1, 1]), "repeats an index"),
    "EE and translation lengths differ": (dict(ee_pos_state_indices=[0, 1]), "2 indices for 3 translation"),
    "negative EE index": (dict(ee_pos_state_indices=[-1, 1, 2]), "distinct indices >= 0"),
    "EE index past state_dim": (dict(state_dim=2), r"ee_pos_state_indices: \[2\] out of range for layout.state_dim=2"),
    "workspace low above high": (dict(workspace_low=[0.8, -0.3, 0.1]), "each low must be finite and below its high"),
    "workspace of the wrong length": (dict(workspace_high=[0.8, 0.3]), "give 3 values each"),
    "workspace NaN": (dict(workspace_low=[float("nan"), -0.3, 0.1]), "finite"),
    "zero per-step limit": (dict(max_translation_per_step=0.0), "max_translation_per_step: 0.0"),
    "negative fps": (dict(fps=-10.0), "fps: -10.0"),
    "absolute space without targets": (dict(action_space="absolute_ee"), "target_state_indices: None"),
    "relative space with targets": (dict(target_state_indices=[0, 1, 2]), "leave it unset"),
    "unknown action space": (dict(action_space="velocity"), "is not a valid ActionSpace"),
}


@pytest.mark.parametrize("fault", list(BAD_LAYOUTS))
def test_bad_layout_is_refused_naming_the_field(fault):
    change, message = BAD_LAYOUTS[fault]
    with pytest.raises(ValueError, match=message):
        RobotLayoutConfig(**(asdict(LAYOUT) | change))


def test_a_layout_changed_in_code_after_it_was_built_is_checked_again_by_the_monitor():
    layout = replace(LAYOUT)
    layout.gripper_action_index = 9
    with pytest.raises(ValueError, match="gripper_action_index"):
        SafetyMonitor(_config(layout), FaultScorer())


def _config(layout):
    config = SafetyLayerConfig(layout=LAYOUT, frame_shape=[16, 16, 3], recovery=RecoveryConfig(max_resets=0))
    config.layout = layout
    return config


@pytest.mark.parametrize("envelope, message", [
    (EnvelopeConfig(max_step=[0.03, 0.03]), "envelope.max_step"),
    (EnvelopeConfig(max_step=[0.03, 0.03, -1.0]), "envelope.max_step"),
    (EnvelopeConfig(workspace_low=[0.0, 0.0, 0.0]), "give both or neither"),
    (EnvelopeConfig(workspace_low=[1.0, 0.0, 0.0], workspace_high=[0.5, 1.0, 1.0]), "every low below its high"),
    (EnvelopeConfig(gripper_low=1.0, gripper_high=0.0), "gripper_low"),
])
def test_bad_envelope_is_refused_naming_the_field(envelope, message):
    with pytest.raises(ValueError, match=message):
        SafetyLayerConfig(layout=LAYOUT, envelope=envelope)


def test_a_bad_preset_names_its_file_and_field(tmp_path):
    preset = tmp_path / "robot.yaml"
    layout = json.loads(json.dumps(asdict(LAYOUT)))  # the action space as plain text
    preset.write_text(yaml.safe_dump({"layout": layout | {"gripper_action_index": 9}}))
    with pytest.raises(ValueError, match=r"robot.yaml.*layout.gripper_action_index: \[9\] out of range for "
                                         r"layout.action_dim=4; use indices in 0..3"):
        resolve_preset("bowl", preset)


def _model(centre, dim=3):
    rng = np.random.default_rng(0)
    return SuccessModel.fit(rng.normal(centre[:dim], 0.01, size=(60, dim)), max_components=1)


@pytest.mark.parametrize("model, message", [
    (lambda: _model([0.5, 0.0, 0.3, 0.1], dim=4), "fitted on 4-dimensional poses"),
    (lambda: _model([0.5, 0.0], dim=2), "fitted on 2-dimensional poses"),
    (lambda: _model([1.5, 0.9, 1.2]), "its poses lie outside layout.workspace_low/high"),
    (lambda: SuccessModel([1.0], [[0.5, 0.0, np.nan]], [np.eye(3) * 1e-4]), "not finite"),
])
def test_a_success_model_that_cannot_serve_the_layout_fails_the_build(model, message):
    config = SafetyLayerConfig(layout=LAYOUT, frame_shape=[16, 16, 3], recovery=RecoveryConfig(max_resets=1))
    with pytest.raises(ValueError, match=message):
        SafetyMonitor(config, FaultScorer(), model())


def test_a_success_model_file_is_named_in_the_error(tmp_path):
    path = _model([1.5, 0.9, 1.2]).save(tmp_path)
    config = SafetyLayerConfig(layout=LAYOUT, recovery=RecoveryConfig(max_resets=1))
    with pytest.raises(ValueError, match=f"{path}: its poses lie outside"):
        SafetyMonitor(config, FaultScorer(), SuccessModel.load(path))
    path.write_text(json.dumps({"weights": [1.0]})[:-3])  # truncated
    with pytest.raises(ValueError, match=f"{path}: not a success model"):
        SuccessModel.load(path)


def test_the_shipped_bowl_preset_builds_and_holds_a_valid_envelope():
    config = resolve_preset("bowl")
    assert config.envelope.enabled and config.layout.state_dim == 14 and not config.recovery.resume_after_give_up
    make_fault_layer().close()
