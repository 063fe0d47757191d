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
  workspace_low: [0.25, -0.30, 0.10]
  workspace_high: [0.70, 0.30, 0.45]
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
  # After giving up, hand back once the alarm has been clear for settle_s (false: hold still to the end).
  resume_after_give_up: true
  # true: after ER1/ER2 clear, move to a start pose from the success model before handing back (safety-eval
  # --layer.recovery.hand_back_from_start=true). For policies that resume poorly where they were stopped
  # (octo; docs/decisions/0009-recovery-ladder.md).
  hand_back_from_start: false
  seed: 0
state_key: observation.state
frame_shape: [128, 128, 3]
# Simulated time stops while the layer computes, so here the budget only catches a hung or pathologically
# slow detector (a shared 2-core CPU measured ~0.25 s per ResNet-18 frame under load). On a real arm set
# it to the control period (0.1 s at 10 fps): a later score can no longer gate the current action.
detector_latency_budget_s: 2.0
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
