# Safety-layer preset for the bowl scene (lerobot_env_bowl): read by safety-eval for --env.type=bowl.
# observation.state = [ee_x, ee_y, ee_z, ee_roll, ee_pitch, ee_yaw, gripper_opening, joint_1..7];
# action = [dx, dy, dz, droll, dpitch, dyaw, gripper], translations clipped to +-0.03 m per step.
layout:
  ee_pos_state_indices: [0, 1, 2]
  translation_action_indices: [0, 1, 2]
  gripper_action_index: 6
  action_dim: 7
  max_translation_per_step: 0.03
  fps: 10.0
  # The box recovery targets are clipped to (ER2 offsets, ER3 start poses).
  workspace_low: [0.25, -0.30, 0.10]
  workspace_high: [0.70, 0.30, 0.45]
  # Relative end-effector deltas: a hold is zero motion (absolute_ee / absolute_joint hold the last measured
  # pose or joint positions, read at target_state_indices; docs/decisions/0019-fail-safe-envelope.md).
  action_space: relative_ee
  state_dim: 14
# Every executed action passes through this envelope (docs/decisions/0019-fail-safe-envelope.md). Its
# bounds lie outside the bowl env's own (the env clips to its action_space and workspace anyway), so
# nominal episodes execute exactly what they did without it and never count a clamp; on a robot whose
# driver does not clip, it is what stops a policy's 1e6 from reaching the arm.
envelope:
  enabled: true
  # dx, dy, dz (m) and droll, dpitch, dyaw (rad) per step: 1.5x the env's clip (0.03 m, 0.15 rad), as
  # the scripted expert's proportional steps reach 0.0316 m (20 nominal episodes) and the env clips them.
  max_step: [0.045, 0.045, 0.045, 0.225, 0.225, 0.225]
  # The env's grip-site workspace, (0.20, -0.40, 0.035)..(0.75, 0.40, 0.55), widened by one 0.045 m step:
  # an arm inside the env's box never leaves this one in a step.
  workspace_low: [0.155, -0.445, -0.01]
  workspace_high: [0.795, 0.445, 0.595]
  gripper_low: 0.0
  gripper_high: 1.0
  # A policy action beyond 10x a per-step limit (0.45 m) is refused (a hold), not clamped: it is broken.
  refuse_factor: 10.0
# A camera that keeps returning its last frame while the arm moves more than min_motion (m) per step, 3
# times in a row, holds the arm until its frame changes; a non-advancing `timestamp` holds at once
# (docs/decisions/0019-fail-safe-envelope.md).
stale_input:
  enabled: true
  max_stale_frames: 3
  min_motion: 0.01
  # Values of a frame compared (of 49,152 in a 128x128 frame): a moving camera changes nearly all.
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
  er2_sigma_d: 0.02
  settle_s: 0.5
  position_tolerance: 0.005
  move_timeout_s: 3.0
  max_resets: 2
  # After giving up, hold still until the layer is reset (a new episode, an operator's acknowledgement), as
  # a protective stop asks (docs/decisions/0020-hold-until-reset.md). true, an explicit opt-in: hand back
  # once the alarm has been clear for settle_s (docs/decisions/0009-recovery-ladder.md).
  resume_after_give_up: false
  # true: after ER1/ER2 clear, move to a start pose from the success model before handing back (safety-eval
  # --layer.recovery.hand_back_from_start=true). For policies that resume poorly where they were stopped
  # (octo; docs/decisions/0009-recovery-ladder.md).
  hand_back_from_start: false
  seed: 0
state_key: observation.state
frame_shape: [128, 128, 3]
# Watchdog budgets in control periods (0.1 s at 10 fps): a score or an action later than this holds the
# arm while the call goes on on its thread (docs/decisions/0019-fail-safe-envelope.md). Simulated time stops
# while the layer computes, so here they only catch a hung or pathologically slow call (a shared 2-core
# CPU measured ~0.25 s per ResNet-18 frame under load; octo's step takes 17-28 ms). On a real arm set them
# to 1: a later score can no longer gate the current action. The policy's first call is not bounded.
detector_budget_periods: 20
policy_budget_periods: 20
# Score each frame on this thread while the policy computes its action for the same frame on another.
concurrent_detection: true
# Score every frame. A chunked policy whose steps are mostly queue pops (ACT) may use 2-10: frames are
# then scored every n-th step while nothing is amiss, and every step once a frame is over threshold
# (docs/decisions/0006-detection-stride.md).
detection_stride: 1
# Start check: the first frame also raises the alarm alone when it reaches the detector's `start` level (a
# quantile of held-out nominal episodes' first frames; docs/decisions/0007-start-check.md);
# safety-eval --layer.start_check=false turns it off.
start_check: true
# Release pause (s): when the filtered gripper command first says open, hold still this long with the
# gripper closed while frames are judged, then let go there. Octo, 400 `paper` episodes: 321 succeeded
# against 317 without it, nominal 374 against 373; ACT, 150: 136 against 135, nominal 146 against 147
# (docs/decisions/0008-release-pause.md). safety-eval --layer.release_pause_s=0 turns it off.
release_pause_s: 0.2
