# The paper's anomaly types with the onset drawn anywhere in a nominal rollout (0-4 s of sim time; a
# nominal episode takes about 3.3 s), not only at the start or in the approach: some begin while the
# apple is being placed or after it was let go. Removed after 5-8 s, as in `paper`.
description: The paper's anomaly types, onset anywhere in the episode
nominal_fraction: 0.0
timing:
  onset: [0.0, 4.0]
  at_start: 0.0
injectors:
  camera_covered: {}
  bowl_covered: {}
  bowl_removed: {return_elsewhere: 0.5}
  bowl_upside_down: {}
  bowl_shaken: {}
  bowl_moved: {}
  motion_blur: {}
