# Every built-in injector: the paper's, plus a hand entering the wrist view (the paper's Fig. 2),
# a lighting change and a distractor object on the table.
description: All built-in anomaly injectors
nominal_fraction: 0.0
injectors:
  camera_covered: {}
  bowl_covered: {}
  bowl_removed: {return_elsewhere: 0.5}
  bowl_upside_down: {}
  bowl_shaken: {}
  bowl_moved: {}
  motion_blur: {}
  hand_obstruction: {}
  lighting_change: {}
  distractor: {}
