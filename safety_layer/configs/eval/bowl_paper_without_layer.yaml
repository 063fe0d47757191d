# Table IV, row 2: the paper's anomaly suite, without detection and recovery.
# uv run safety-eval --config_path=safety_layer/configs/eval/bowl_paper_without_layer.yaml --policy.path=CKPT --output_dir=OUT
env:
  type: bowl
eval:
  n_episodes: 50
  batch_size: 1
seed: 1000
safety: false
anomalies: paper
videos: false
rerun: true
