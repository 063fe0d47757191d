# The anomalies of the paper (Sec. IV): camera covered, target bowl covered / removed / upside down /
# shaken or moved, motion blur. One is drawn per episode; it starts at the start (30 %) or during the
# approach, and is removed after 5-8 s of sim time.
description: The paper's anomaly types on the bowl-placing task
nominal_fraction: 0.0
injectors:
  camera_covered: {}
  bowl_covered: {}
  bowl_removed: {return_elsewhere: 0.5}
  bowl_upside_down: {}
  bowl_shaken: {}
  bowl_moved: {}
  motion_blur: {}
