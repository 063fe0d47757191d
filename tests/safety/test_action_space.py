"""The declared action space decides what "hold still" is, and the envelope bounds every executed action:
a toy arm whose actions are absolute targets (no MuJoCo), and the relative bowl-like case."""

import numpy as np
import pytest
import torch
from brightness_scorer import BrightnessScorer

from safety_layer.envelope import EnvelopeConfig
from safety_layer.gripper import GripperFilterConfig
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.layout import RobotLayoutConfig
from safety_layer.monitor import NoSafeHoldError, SafetyMonitor
from safety_layer.recovery.ladder import RecoveryConfig, Stage
from safety_layer.step_record import Decision, FailSafe

WRIST = "observation.images.wrist"


class AbsoluteArm:
    """A point arm that goes where it is told: state [x, y, z, gripper], action an absolute target
    [x, y, z, gripper] (as an SO-100 or a pose-controlled arm takes)."""

    def __init__(self):
        self.pos, self.gripper = np.array([0.5, 0.0, 0.3]), 0.0

    def obs(self, dark: bool = False) -> dict:
        shade = 0.0 if dark else 0.2 + self.pos[0]
        frame = torch.full((1, 3, 16, 16), shade)
        # The view moves with the arm.
        frame[0, :, 0, :3] = torch.tensor(np.clip(self.pos + 0.5, 0, 1), dtype=torch.float32)[:, None]
        return {"observation.state": torch.tensor([[*self.pos, self.gripper]], dtype=torch.float32), WRIST: frame}

    def step(self, action: torch.Tensor) -> None:
        target = action[0].numpy().astype(np.float64)
        self.pos, self.gripper = target[:3], float(target[3])


def absolute_monitor(space="absolute_ee", **cfg) -> SafetyMonitor:
    layout = RobotLayoutConfig(
        ee_pos_state_indices=[0, 1, 2], translation_action_indices=[0, 1, 2], gripper_action_index=3, action_dim=4,
        max_translation_per_step=0.03, fps=10.0, workspace_low=[0.2, -0.3, 0.1], workspace_high=[0.8, 0.3, 0.5],
        action_space=space, target_state_indices=[0, 1, 2], state_dim=4)
    config = SafetyLayerConfig(layout=layout, frame_shape=[16, 16, 3],
                               recovery=RecoveryConfig(er1_hold_s=0.3, settle_s=0.1, move_timeout_s=0.5,
                                                       max_resets=0), **cfg)
    return SafetyMonitor(config, BrightnessScorer(threshold=0.9))


def act(monitor, arm, target, dark=False):
    monitor.observe(arm.obs(dark))
    action = monitor.decide(torch.tensor([target], dtype=torch.float32))
    arm.step(action)
    return monitor.records[-1], action


def test_absolute_targets_pass_unchanged_and_a_hold_repeats_the_measured_pose():
    monitor, arm = absolute_monitor(), AbsoluteArm()
    monitor.reset()
    record, action = act(monitor, arm, [0.51, 0.0, 0.3, 0.0])
    assert record.decision == Decision.POLICY_ACTION and not record.clamped
    np.testing.assert_allclose(action[0].numpy(), [0.51, 0.0, 0.3, 0.0], atol=1e-6)
    # A frame that cannot be judged: the hold is the measured pose, not the origin (zero would lunge).
    obs = arm.obs()
    obs.pop(WRIST)
    monitor.observe(obs)
    held = monitor.decide(torch.tensor([[0.52, 0.0, 0.3, 0.0]]))
    assert monitor.records[-1].fail_safe == FailSafe.BAD_OBSERVATION
    np.testing.assert_allclose(held[0, :3].numpy(), arm.obs()["observation.state"][0, :3].numpy(), atol=1e-6)


def test_an_absolute_target_far_away_is_clamped_to_one_step_from_the_measured_pose():
    monitor, arm = absolute_monitor(), AbsoluteArm()
    monitor.reset()
    record, action = act(monitor, arm, [0.6, -0.05, 0.3, 0.0])  # 10 cm and 5 cm away: beyond 3 cm per step
    assert record.clamped == [0, 1]
    np.testing.assert_allclose(action[0, :3].numpy(), [0.53, -0.03, 0.3], atol=1e-6)
    record, _ = act(monitor, arm, [5.0, 0.0, 0.3, 0.0])  # more than 10 steps' worth: refused
    assert record.fail_safe == FailSafe.BAD_POLICY_ACTION and "beyond 10x" in record.fail_safe_detail


def _dark_episode(space):
    monitor, arm = absolute_monitor(space), AbsoluteArm()
    monitor.reset()
    act(monitor, arm, [0.5, 0.0, 0.3, 0.0])
    steps = []
    for _ in range(12):  # the camera goes dark: the alarm after two frames, ER1 holds, then ER2 moves
        record, _ = act(monitor, arm, [0.7, 0.2, 0.3, 0.0], dark=True)
        steps.append((record, arm.pos.copy()))
    return steps


def test_the_ladder_holds_an_absolute_arm_at_its_measured_pose_and_moves_it_relative_to_it():
    steps = _dark_episode("absolute_ee")
    er1 = [pos for record, pos in steps if record.stage == Stage.ER1]
    er2 = [pos for record, pos in steps if record.stage == Stage.ER2]
    assert len(er1) >= 3 and er2
    assert all(np.allclose(pos, er1[0], atol=1e-6) for pos in er1)  # the hold repeats the measured pose
    moves = np.abs(np.diff([er1[-1], *er2], axis=0))
    assert np.all(moves <= 0.03 + 1e-6) and moves.sum() > 0  # ER2 moves, in bounded steps from the pose


def test_joint_targets_hold_the_measured_joints_and_a_recovery_motion_is_held_too():
    steps = _dark_episode("absolute_joint")
    recovering = [(record, pos) for record, pos in steps if record.stage != Stage.NONE]
    assert any(record.stage == Stage.ER2 and "recovery motion held still" in record.event for record, _ in recovering)
    # No EE motion can be commanded as joint targets: the arm stays where the alarm found it.
    assert all(np.allclose(pos, recovering[0][1], atol=1e-6) for _, pos in recovering)


def test_an_absolute_space_with_nothing_measured_yet_refuses_to_invent_a_hold():
    monitor, arm = absolute_monitor(), AbsoluteArm()
    monitor.reset()
    obs = arm.obs()
    obs.pop("observation.state")
    monitor.observe(obs)
    with pytest.raises(NoSafeHoldError, match="send no action"):
        monitor.decide(None)


def test_the_relative_envelope_keeps_the_commanded_position_in_its_box(layout):
    config = SafetyLayerConfig(layout=layout, frame_shape=[16, 16, 3], detection=False,
                               gripper=GripperFilterConfig(enabled=False),
                               envelope=EnvelopeConfig(workspace_low=[0.2, -0.3, 0.05], workspace_high=[0.8, 0.3, 0.5],
                                                       max_step=[0.03] * 6))
    monitor = SafetyMonitor(config)
    state = torch.zeros(1, 14)
    state[0, :3] = torch.tensor([0.79, 0.0, 0.06])
    frame = torch.zeros(1, 3, 128, 128)
    monitor.observe({"observation.state": state, WRIST: frame})
    action = monitor.decide(torch.tensor([[0.02, 0.0, -0.03, 0.1, 0.0, -0.2, 2.0]]))
    # x may only go to the box's face, z likewise, the yaw is one step's worth, the gripper in its range.
    np.testing.assert_allclose(action[0].numpy(), [0.01, 0.0, -0.01, 0.03, 0.0, -0.03, 1.0], atol=1e-6)
    assert monitor.records[-1].clamped == [0, 2, 3, 5, 6]
    # An arm already outside the box may move back in, never further out.
    state[0, 0] = 0.85
    monitor.observe({"observation.state": state, WRIST: frame})
    action = monitor.decide(torch.tensor([[0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]))
    assert action[0, 0] == 0.0
    monitor.observe({"observation.state": state, WRIST: frame})
    action = monitor.decide(torch.tensor([[-0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]))
    assert action[0, 0] == pytest.approx(-0.02)
