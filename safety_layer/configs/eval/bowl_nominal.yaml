# Table IV, row 1: nominal episodes, no detection or recovery (the gripper filter stays on).
# uv run safety-eval --config_path=safety_layer/configs/eval/bowl_nominal.yaml --policy.path=CKPT --output_dir=OUT
env:
  type: bowl
eval:
  n_episodes: 50
  batch_size: 1
seed: 1000
safety: false
videos: false
rerun: true
