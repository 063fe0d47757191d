# The anomalies of the paper (Sec. IV): camera covered, target bowl covered / removed / upside down /
# shaken or moved, motion blur. One is drawn per episode; it starts at the start (30 %) or during the
# approach, and is removed after 5-8 s of sim time. "During the approach" as in the paper ("removing
# the bowl while the robot is moving towards it"): the onset is drawn from 0.5-3 s, and comes no later
# than the moment the gripper is within 10 cm of the target bowl (horizontally), about 0.9 s before a
# policy lets go. `paper_fixed_onset` keeps the 0.5-3 s window alone.
description: The paper's anomaly types on the bowl-placing task, introduced while the arm approaches
nominal_fraction: 0.0
timing:
  approach_radius: 0.10
injectors:
  camera_covered: {}
  bowl_covered: {}
  bowl_removed: {return_elsewhere: 0.5}
  bowl_upside_down: {}
  bowl_shaken: {}
  bowl_moved: {}
  motion_blur: {}
