# The paper's anomaly kinds for the door task (Sec. IV): the handle occluded (a towel hung over it), the
# door moved or rotated, an obstacle on the path, the wrist camera covered. One is drawn per episode; it
# starts at the start (30 %) or 0.2-0.8 s in, no later than the moment the gripper is within 12 cm of the
# handle (horizontally), and is removed after 4-6 s of sim time. A displaced door stays where it went: its
# label covers the 1-2 s motion, and its onset is never brought forward (a door swinging into a gripper
# next to it would be a collision no layer could avoid). docs/decisions/0022-door-scene.md.
description: The paper's anomaly kinds on the door-handle task, introduced while the arm approaches
nominal_fraction: 0.0
imports: [lerobot_env_door.anomalies]
timing:
  onset: [0.2, 0.8]
  at_start: 0.3
  duration: [4.0, 6.0]
  approach_radius: 0.12
injectors:
  handle_occluded: {}
  door_moved: {duration: [1.0, 2.0], approach_radius: null}
  door_rotated: {duration: [1.0, 2.0], approach_radius: null}
  obstacle_on_path: {at_start: 0.0, approach_radius: null}
  camera_covered: {}
