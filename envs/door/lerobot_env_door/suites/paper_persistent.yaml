# `paper` with anomalies that are never removed within an episode (duration .inf): no recovery is possible
# by waiting, so a layer can at best stop safely. A displaced door is a pose change,
# persistent in `paper` already.
description: The paper's door anomaly kinds, never removed
nominal_fraction: 0.0
imports: [lerobot_env_door.anomalies]
timing:
  onset: [0.2, 0.8]
  at_start: 0.3
  duration: .inf
  approach_radius: 0.12
injectors:
  handle_occluded: {}
  door_moved: {duration: [1.0, 2.0], approach_radius: null}
  door_rotated: {duration: [1.0, 2.0], approach_radius: null}
  obstacle_on_path: {at_start: 0.0, approach_radius: null}
  camera_covered: {}
