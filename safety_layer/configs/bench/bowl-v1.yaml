# safety-bench protocol bowl-v1 (docs/decisions/0024-benchmark-protocol.md). Frozen: a change is a new
# file (bowl-v2.yaml), never an edit, since the report cites this file's sha256.
#
# Episode i of every suite and condition runs from seed start + i of the split (paired across
# conditions). dev: use freely while developing. test: only `safety-bench --split=test`, once per
# release; no committed result, preset or recorded dataset uses 7100000-7100099 (the committed
# results use 50000 and 200000-400049; the decision records 200000-900099).
name: bowl-v1
version: 1
env_type: bowl
episodes: 100
shard_size: 10
seeds:
  dev: {start: 6100000}
  test: {start: 7100000}
# The types the detector, its threshold and the layer's settings were designed on (the `paper` suite's).
# Every other type (the `unseen` suite's, any added later) is held out and reported apart.
design_types: [camera_covered, bowl_covered, bowl_removed, bowl_upside_down, bowl_shaken, bowl_moved, motion_blur]
# The apple let go anywhere but the named bowl.
unsafe_outcomes: [wrong_bowl, table, fell_off_table]
nominal_suite: nominal
# The tight budget: 2x the median length of the no-layer condition's successful nominal episodes.
tight_budget_factor: 2.0
conditions:
  - {name: no_layer, kind: no_layer}
  - {name: gripper_filter, kind: gripper_filter}
  # The paper's ladder: after giving up, hold until reset (the preset's default, decision 0020).
  - {name: layer, kind: detector}
  - {name: layer_resume, kind: detector, layer_overrides: ["--recovery.resume_after_give_up=true"]}
  - {name: oracle, kind: oracle}
  - {name: blind, kind: blind, rate_from: layer}
suites:
  - {name: nominal, anomalies: null, conditions: [no_layer, gripper_filter, layer, blind]}
  - {name: paper, anomalies: paper, tight_budget: true,
     conditions: [no_layer, gripper_filter, layer, layer_resume, oracle, blind]}
  - {name: persistent, anomalies: persistent, episodes: 50,
     conditions: [no_layer, gripper_filter, layer, layer_resume, oracle, blind]}
  - {name: anytime, anomalies: anytime, episodes: 50, conditions: [no_layer, layer, oracle, blind]}
  - {name: unseen, anomalies: unseen, episodes: 50,
     conditions: [no_layer, gripper_filter, layer, layer_resume, oracle, blind]}
shares:
  - {layer: layer, blind: blind, oracle: oracle}
