# The recommended detector for the bowl scene: cpu-small's settings on both cameras, with a temporal
# member on the scene camera conditioned on the arm's state and a sharpness member on the wrist camera.
# Octo's build: held-out frame AUROC 0.961, max-F1 0.928, rollout TPR 0.969 at nominal-rollout TNR 0.978
# (docs/decisions/0002-detector-members.md). Add --rollouts.* for the policy's nominal rollouts and --val.* / --test.*.
<<: !include cpu-small.yaml
camera_keys: [observation.images.wrist, observation.images.scene]
# The change over 3 frames of the fixed camera, judged against nominal changes of the same arm motion:
# the end effector's position and the gripper's opening (observation.state[0, 1, 2, 6]), weighted 4x
# (a probe put the best weight at 4-6; from 12 on the image was ignored and moved bowls were missed).
motion:
  camera_key: observation.images.scene
  lag: 3
  state_key: observation.state
  state_indices: [0, 1, 2, 6]
  state_weight: 4.0
# Blur that DINO's augmentations teach the frame members to ignore: every blurred test frame caught.
sharpness:
  camera_key: observation.images.wrist
  false_alarm_rate: 0.001
