# Table IV, row 3 and Table V: the paper's anomaly suite with detection and recovery.
# uv run safety-eval --config_path=bowl_paper_with_layer --policy.path=CKPT \
#     --detector.path=outputs/detector --success_model.path=outputs/success_model --output_dir=OUT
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
safety: true
anomalies: paper
videos: false
rerun: true
