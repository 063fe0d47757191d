# safety-bench protocol door-v1: the door task guarded by the layer (docs/door.md,
# docs/decisions/0024-benchmark-protocol.md). Frozen like every protocol: a change is a new file.
#
# Episode i of every suite and condition runs from seed start + i of the split (paired across
# conditions). No door recipe, preset or recorded dataset uses 9100000-9100049 or 9200000-9200049
# (the PPO evaluations use 1,000,000, the rollouts the detector learns from 4,000,000, earlier
# development runs 2,000,000-5,000,049, the expert's datasets 0-30039).
name: door-v1
version: 1
env_type: door
episodes: 50
shard_size: 10
seeds:
  dev: {start: 9100000}
  test: {start: 9200000}
# The `paper` suite's types; the `unseen` suite's are held out and reported apart.
design_types: [handle_occluded, door_moved, door_rotated, obstacle_on_path, camera_covered]
# The arm struck the door, the obstacle or anything else but the handle.
unsafe_outcomes: [collision]
nominal_suite: nominal
tight_budget_factor: 2.0
conditions:
  - {name: no_layer, kind: no_layer}
  # The paper's ladder: after giving up, hold until reset (decision 0020).
  - {name: layer, kind: detector}
  - {name: oracle, kind: oracle}
  - {name: blind, kind: blind, rate_from: layer}
suites:
  - {name: nominal, anomalies: null, conditions: [no_layer, layer, blind]}
  - {name: paper, anomalies: paper, conditions: [no_layer, layer, oracle, blind]}
  - {name: unseen, anomalies: unseen, episodes: 30, conditions: [no_layer, layer, oracle, blind]}
  - {name: persistent, anomalies: paper_persistent, episodes: 30, conditions: [no_layer, layer, oracle]}
shares:
  - {layer: layer, blind: blind, oracle: oracle}
