# Table IV, row 2: the paper's anomaly suite, without detection and recovery.
# uv run safety-eval --config_path=bowl_paper_without_layer --policy.path=CKPT --output_dir=OUT
env:
  type: bowl
eval:
  n_episodes: 50
  batch_size: 1
seed: 1000
# The layer preset: the shipped bowl_<policy.type>.yaml if there is one, else bowl.yaml; override its
# fields with --layer.<field>=VALUE (e.g. --layer.detection_stride=2).
layer:
  preset: null
safety: false
anomalies: paper
videos: false
rerun: true
