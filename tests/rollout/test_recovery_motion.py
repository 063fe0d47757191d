"""The monitor carries out the ladder's motions through the injected `RecoveryMotion`: on a joint-target
robot `JointTargetStep` makes ER2 a bounded joint offset from the measured joints, while without it a
recovery motion holds still; both pass through the envelope (docs/decisions/0026-rollout-integration.md)."""

import numpy as np
import pytest
import torch
from rollout_kit import IMAGE_SIZE, WRIST, ScriptedScorer, layer_config

from safety_layer.layout import ActionSpace
from safety_layer.monitor import SafetyMonitor
from safety_layer.recovery.ladder import Stage
from safety_layer.recovery.motion import JointTargetStep
from safety_layer.step_record import Decision

JOINTS = np.array([0.0, -0.4, 0.1, -2.2, 0.0, 1.9, 0.8])


def _observation(joints: np.ndarray) -> dict:
    state = torch.tensor([[*joints, 0.0]], dtype=torch.float32)
    return {"observation.state": state, WRIST: torch.full((1, IMAGE_SIZE, IMAGE_SIZE, 3), 90, dtype=torch.uint8)}


def _anomalous_episode(motion):
    """Every frame over the threshold and the arm kept where it is; (record, executed joints) per tick."""
    config = layer_config("--recovery.er1_hold_s=0.1", "--recovery.settle_s=0.1", "--recovery.er2_sigma_d=0.5")
    scorer = ScriptedScorer()
    scorer.level = 0.9
    monitor = SafetyMonitor(config, scorer, recovery_motion=None if motion is None else motion(config.layout))
    monitor.reset(episode_seed=0)
    ticks = []
    for _ in range(20):
        monitor.observe(_observation(JOINTS))
        executed = monitor.decide(torch.tensor([[*(JOINTS + 0.02), 0.0]])).reshape(-1).numpy()
        ticks.append((monitor.records[-1], executed[:7].astype(np.float64)))
    monitor.detector_watchdog.close()
    return ticks


def test_joint_target_step_moves_the_joints_by_the_ladders_bounded_step():
    er2 = [(r, j) for r, j in _anomalous_episode(JointTargetStep)
           if r.stage == Stage.ER2 and r.decision == Decision.RECOVERY_MOTION]
    assert er2
    steps = np.array([joints - JOINTS for _, joints in er2])
    assert np.abs(steps).max() <= 0.05 + 1e-6  # layout.max_translation_per_step, per joint
    assert np.abs(steps).max() > 0.04  # sigma 0.5 rad: the offset is far, so the first steps hit the bound
    assert all(np.allclose(r.executed_action[:7], j, atol=1e-6) for r, j in er2)  # what the record says was sent
    assert "joint-space recovery motion" in er2[-1][0].event


def test_without_a_joint_motion_a_joint_target_recovery_holds_the_measured_joints():
    er2 = [(r, j) for r, j in _anomalous_episode(None) if r.stage == Stage.ER2]
    assert er2 and all(r.decision == Decision.RECOVERY_MOTION for r, _ in er2)
    assert all(np.allclose(joints, JOINTS, atol=1e-6) for _, joints in er2)
    assert "recovery motion held still" in er2[-1][0].event


def test_joint_target_step_refuses_a_layout_it_cannot_drive():
    layout = layer_config().layout
    layout.translation_action_indices = [0, 1, 2]
    with pytest.raises(ValueError, match="one joint per"):
        JointTargetStep(layout)
    layout.action_space = ActionSpace.ABSOLUTE_EE
    with pytest.raises(ValueError, match="absolute_joint"):
        JointTargetStep(layout)
