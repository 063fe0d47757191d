# Table IV, row 1: nominal episodes, no detection or recovery (the gripper filter stays on).
# uv run safety-eval --config_path=bowl_nominal --policy.path=CKPT --output_dir=OUT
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
videos: false
rerun: true
