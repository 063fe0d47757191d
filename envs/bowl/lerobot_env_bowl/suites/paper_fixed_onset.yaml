# The paper's anomaly types with a fixed onset window: at the start (30 %) or at 0.5-3 s of sim time,
# whatever the arm is doing then, removed after 5-8 s. For a policy that lets go of the apple within 2 s,
# about a third of these begin after the release, where no recovery can help (see `paper`, which keeps
# them in the approach). The detector's labelled datasets (eval/record_datasets.sh) use this suite.
description: The paper's anomaly types, onset drawn from a fixed time window
nominal_fraction: 0.0
injectors:
  camera_covered: {}
  bowl_covered: {}
  bowl_removed: {return_elsewhere: 0.5}
  bowl_upside_down: {}
  bowl_shaken: {}
  bowl_moved: {}
  motion_blur: {}
