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
  # >0: ER1's pause ends once the alarm has been clear this long (s). 0.5 gave octo 78 % under the paper
  # suite against 77 % and the same nominal episodes (docs/results-history.md, "Fix 1, ending ER1's
  # pause"): off.
  er1_release_after_clear_s: 0.0
  er2_sigma_d: 0.02
  settle_s: 0.5
  position_tolerance: 0.005
  move_timeout_s: 3.0
  max_resets: 2
  # After giving up, hand back once the alarm has been clear for settle_s (false: hold still to the end).
  resume_after_give_up: true
  # An alarm this soon (s) after a hand-back goes on from the next stage instead of ER1. 2.0 gave ACT the
  # same success under anomalies (77 % pooled either way, on the paper_fixed_onset suite;
  # docs/results-history.md, "Going on up the ladder"): off.
  recurrence_s: 0.0
  # true: after ER1/ER2 clear, move to a start pose from the success model before handing back (safety-eval
  # --hand_back_from_start=true). For policies that resume poorly where they were stopped (octo;
  # docs/results-history.md).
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
# then scored every n-th step while nothing is amiss, and every step once a frame is over threshold.
detection_stride: 1
# Hysteresis: while recovering, a frame counts as anomalous from this fraction of the threshold on.
# 0.9 did not help octo's paper suite (65 % under anomalies either way, 85 % against 87 % nominal with
# the layer; docs/results-history.md, "Removed bowls"), so both directions use the same threshold.
clear_threshold_fraction: 1.0
# Start check: the first frame also raises the alarm alone when it reaches the detector's `start` level (a
# quantile of held-out nominal episodes' first frames); safety-eval --start_check=false turns it off.
start_check: true
# Release check: the frame on which the gripper is about to open is also judged against nominal release
# frames (a detector trained with --release.camera_key); unlike them, the gripper stays closed and the
# alarm rises. Over octo's 4 x 2 x 50 bowl episodes it won 4 and lost 4 under the paper suite, and won 2
# and lost 2 nominal ones (docs/results-history.md, "Previous version: a release check"): off;
# safety-eval --release_check=true turns it on.
release_check: false
# Release pause (s): when the filtered gripper command first says open, hold still this long with the
# gripper closed while frames are judged, then let go there. Octo, 400 `paper` episodes: 321 succeeded
# against 317 without it, nominal 374 against 373; ACT, 150: 136 against 135, nominal 146 against 147
# (README, "Safety layer", "This version"). safety-eval --release_pause_s=0 turns it off.
release_pause_s: 0.2
