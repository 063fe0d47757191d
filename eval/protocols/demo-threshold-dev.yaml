# Development protocol of decision 0029 (the demo's operating point): demo-v2's nominal and paper suites
# without the blind condition, on bowl-v1's dev seeds (6100000 + i), for choosing among the demo's
# detector thresholds without looking at the demo's own seeds. Its test seeds are never run.
name: demo-threshold-dev
version: 1
env_type: bowl
episodes: 30
shard_size: 10
seeds:
  dev: {start: 6100000}
  test: {start: 6100500}
design_types: [camera_covered, bowl_covered, bowl_removed, bowl_upside_down, bowl_shaken, bowl_moved, motion_blur]
unsafe_outcomes: [wrong_bowl, table, fell_off_table]
nominal_suite: nominal
tight_budget_factor: 2.0
conditions:
  - {name: no_layer, kind: no_layer}
  - {name: layer, kind: detector}
suites:
  - {name: nominal, anomalies: null, conditions: [no_layer, layer]}
  - {name: paper, anomalies: paper, conditions: [no_layer, layer]}
