# Door anomaly kinds outside the paper's set: for detector validation on types never used to pick a
# threshold. A person's hand on the handle, the handle missing, the room lighting, a blurred wrist image.
description: Door anomalies not in the paper's suite
nominal_fraction: 0.0
imports: [lerobot_env_door.anomalies]
timing:
  onset: [0.2, 0.8]
  at_start: 0.3
  duration: [4.0, 6.0]
  approach_radius: 0.12
injectors:
  hand_near_handle: {approach_radius: null}  # it slides in along the door: never near a gripper at the handle
  handle_missing: {}
  lighting_change: {}
  motion_blur: {}
