# Safety-layer preset for the door scene (lerobot_env_door): read by safety-eval for --env.type=door.
# The door env drives the bowl scene's Panda with the bowl's action and state layout:
# observation.state = [ee_x, ee_y, ee_z, ee_roll, ee_pitch, ee_yaw, gripper_opening, joint_1..7];
# action = [dx, dy, dz, droll, dpitch, dyaw, gripper], translations clipped to +-0.03 m per step.
# (observation.environment_state, the handle estimate, is the policy's; the layer does not read it.)
layout:
  ee_pos_state_indices: [0, 1, 2]
  translation_action_indices: [0, 1, 2]
  gripper_action_index: 6
  action_dim: 7
  max_translation_per_step: 0.03
  fps: 10.0
  # The box recovery targets are clipped to (ER2 offsets, ER3 start poses): the nominal task region, the
  # start box (0.26..0.40, -0.15..0.15, 0.26..0.40) and the handle's grasp points (x 0.47..0.66,
  # y -0.17..0.17, z 0.12..0.30), widened by 2 cm; an offset is never pushed past the handle toward the door.
  workspace_low: [0.24, -0.19, 0.10]
  workspace_high: [0.68, 0.19, 0.42]
  # Relative end-effector deltas: a hold is zero motion (docs/decisions/0019-fail-safe-envelope.md).
  action_space: relative_ee
  state_dim: 14
# Every executed action passes through this envelope (docs/decisions/0019-fail-safe-envelope.md). Its
# bounds lie outside the door env's own (the env clips to its action space and workspace anyway), so
# nominal episodes execute exactly what they did without it.
envelope:
  enabled: true
  # dx, dy, dz (m) and droll, dpitch, dyaw (rad) per step: 1.5x the env's clip (0.03 m, 0.15 rad).
  max_step: [0.045, 0.045, 0.045, 0.225, 0.225, 0.225]
  # The env's grip-site workspace, (0.15, -0.40, 0.05)..(0.75, 0.40, 0.60), widened by one 0.045 m step.
  workspace_low: [0.105, -0.445, 0.005]
  workspace_high: [0.795, 0.445, 0.645]
  gripper_low: 0.0
  gripper_high: 1.0
  # A policy action beyond 10x a per-step limit (0.45 m) is refused (a hold), not clamped: it is broken.
  refuse_factor: 10.0
# As the bowl's: a camera repeating its frame 3 times while the arm moves > 1 cm per step holds the arm
# (docs/decisions/0019-fail-safe-envelope.md).
stale_input:
  enabled: true
  max_stale_frames: 3
  min_motion: 0.01
  sample_size: 1024
  timestamp_key: timestamp
gripper:
  window: 5
  open_votes: 3
  open_threshold: 0.5
  open_value: 1.0
  closed_value: 0.0
  enabled: true
  # The door's Panda starts with its gripper open (the bowl's starts closed on the apple): without this
  # the filter closed it on the first step and the opening after it began a release pause
  # (docs/decisions/0030-gripper-start.md).
  start_command: 1.0
# The bowl's ladder (docs/decisions/0009-recovery-ladder.md, 0020-hold-until-reset.md). Holding still
# also lets the door env's perception take a fresh handle fix (it looks only while the arm is still).
recovery:
  er1_hold_s: 4.5
  er2_sigma_d: 0.02
  settle_s: 0.5
  position_tolerance: 0.005
  move_timeout_s: 3.0
  max_resets: 2
  resume_after_give_up: false
  hand_back_from_start: false
  seed: 0
state_key: observation.state
frame_shape: [128, 128, 3]
# Watchdog budgets in control periods (0.1 s at 10 fps), as the bowl's: simulated time stops while the
# layer computes, so here they only catch a hung call; on a real arm set them to 1
# (docs/decisions/0019-fail-safe-envelope.md). PPO's step is a 2-layer MLP, well under a period.
detector_budget_periods: 20
policy_budget_periods: 20
concurrent_detection: true
# A feed-forward policy computes every step: score every frame (docs/decisions/0006-detection-stride.md).
detection_stride: 1
start_check: true
# The door task ends when the gripper closes on the handle; a release (opening) happens only when the
# policy lets go after a missed grasp, which the pause then judges first (docs/decisions/0008-release-pause.md).
release_pause_s: 0.2
