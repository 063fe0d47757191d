# Safety-layer preset for the simulated bowl robot (lerobot_robot_bowl_sim, --robot.type=bowl_sim), read by
# safety-rollout. observation.state = [joint_1.pos .. joint_7.pos, gripper.pos] (rad; gripper 0 holding,
# 1 open); action = the same keys as absolute targets. The ladder works in joint space: its "positions"
# are the 7 joints, ER2 a Gaussian joint offset, ER3 a start configuration from a success model fitted on
# the joints (docs/decisions/0026-rollout-integration.md).
layout:
  ee_pos_state_indices: [0, 1, 2, 3, 4, 5, 6]
  translation_action_indices: [0, 1, 2, 3, 4, 5, 6]
  gripper_action_index: 7
  action_dim: 8
  # A recovery motion moves each joint at most this much per tick (rad; 1.5 rad/s at 30 fps).
  max_translation_per_step: 0.05
  fps: 30.0
  # The Panda's joint limits, inset by 0.05 rad: recovery targets stay inside.
  workspace_low: [-2.8473, -1.7128, -2.8473, -3.0218, -2.8473, -1.6073, -2.8473]
  workspace_high: [2.8473, 1.7128, 2.8473, -0.45, 2.8473, 2.0627, 2.8473]
  # Joint targets: a hold repeats the last measured joints (docs/decisions/0019-fail-safe-envelope.md).
  action_space: absolute_joint
  target_state_indices: [0, 1, 2, 3, 4, 5, 6]
  state_dim: 8
envelope:
  enabled: true
  # Per tick and joint (rad): 0.1 at 30 fps is 3 rad/s, above the sim's servo (0.03 m and 0.15 rad of the
  # hand per tick); a policy target 10x beyond (1 rad) is refused, not clamped.
  max_step: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
  workspace_low: [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -1.6573, -2.8973]
  workspace_high: [2.8973, 1.7628, 2.8973, -0.4, 2.8973, 2.1127, 2.8973]
  gripper_low: 0.0
  gripper_high: 1.0
  refuse_factor: 10.0
stale_input:
  enabled: true
  max_stale_frames: 3
  min_motion: 0.01  # rad of the largest joint motion since the last frame
  sample_size: 1024
  timestamp_key: timestamp
gripper:
  window: 5
  open_votes: 3
  open_threshold: 0.5
  open_value: 1.0
  closed_value: 0.0
  enabled: true
recovery:
  er1_hold_s: 4.5
  er2_sigma_d: 0.05  # rad per joint
  settle_s: 0.5
  position_tolerance: 0.01  # rad
  move_timeout_s: 3.0
  max_resets: 2
  resume_after_give_up: false
  hand_back_from_start: false
  seed: 0
state_key: observation.state
frame_shape: [128, 128, 3]
# A robot runs in real time: a score later than 3 ticks (100 ms) no longer gates the current action, so
# the tick holds. The policy runs in LeRobot's inference engine, outside the layer: its budget is unused.
detector_budget_periods: 3
policy_budget_periods: null
concurrent_detection: true
detection_stride: 1
start_check: true
release_pause_s: 0.2
