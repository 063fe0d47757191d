# Safety-layer preset for LeRobot's SO-100 follower arm (--robot.type=so100_follower, use_degrees: true),
# read by safety-rollout. observation.state = [shoulder_pan, shoulder_lift, elbow_flex, wrist_flex,
# wrist_roll, gripper] (.pos; degrees, the gripper 0 closed .. 100 open); action = the same keys as
# absolute targets. The ladder works in joint space (docs/decisions/0026-rollout-integration.md). Check the
# joint boxes against your arm's calibration (`lerobot-calibrate`) before the first run.
layout:
  ee_pos_state_indices: [0, 1, 2, 3, 4]
  translation_action_indices: [0, 1, 2, 3, 4]
  gripper_action_index: 5
  action_dim: 6
  # A recovery motion moves each joint at most 1 degree per tick (30 deg/s at 30 fps).
  max_translation_per_step: 1.0
  fps: 30.0
  workspace_low: [-100.0, -100.0, -90.0, -95.0, -150.0]
  workspace_high: [100.0, 100.0, 90.0, 95.0, 150.0]
  action_space: absolute_joint
  target_state_indices: [0, 1, 2, 3, 4]
  state_dim: 6
envelope:
  enabled: true
  # Degrees per tick and joint (300 deg/s at 30 fps, above a teleoperated demo's); a policy target 10x
  # beyond (100 degrees) is refused, not clamped.
  max_step: [10.0, 10.0, 10.0, 10.0, 10.0]
  workspace_low: [-110.0, -110.0, -100.0, -105.0, -160.0]
  workspace_high: [110.0, 110.0, 100.0, 105.0, 160.0]
  gripper_low: 0.0
  gripper_high: 100.0
  refuse_factor: 10.0
stale_input:
  enabled: true
  max_stale_frames: 3
  min_motion: 1.0  # degrees of the largest joint motion since the last frame
  sample_size: 1024
  timestamp_key: timestamp
gripper:
  window: 5
  open_votes: 3
  open_threshold: 50.0
  open_value: 100.0
  closed_value: 0.0
  enabled: true
recovery:
  er1_hold_s: 4.5
  er2_sigma_d: 3.0  # degrees per joint
  settle_s: 0.5
  position_tolerance: 1.0  # degrees
  move_timeout_s: 3.0
  max_resets: 2
  resume_after_give_up: false
  hand_back_from_start: false
  seed: 0
state_key: observation.state
# The cameras of docs/rollout.md's commands record 640x480.
frame_shape: [480, 640, 3]
# Real time: a score later than 2 ticks (67 ms) no longer gates the current action, so the tick holds.
detector_budget_periods: 2
policy_budget_periods: null
concurrent_detection: true
detection_stride: 1
start_check: true
release_pause_s: 0.2
