# Anomaly types outside the paper's set: use for detector validation on types never used to pick the threshold.
description: Anomalies not in the paper's suite
nominal_fraction: 0.0
injectors:
  hand_obstruction: {}
  lighting_change: {}
  distractor: {}
