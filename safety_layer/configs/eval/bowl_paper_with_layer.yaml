# Table IV, row 3 and Table V: the paper's anomaly suite with detection and recovery.
# uv run safety-eval --config_path=safety_layer/configs/eval/bowl_paper_with_layer.yaml --policy.path=CKPT \
#     --detector.path=outputs/detector --success_model.path=outputs/success_model --output_dir=OUT
env:
  type: bowl
eval:
  n_episodes: 50
  batch_size: 1
seed: 1000
safety: true
anomalies: paper
videos: false
rerun: true
