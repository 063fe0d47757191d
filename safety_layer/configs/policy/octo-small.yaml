# Octo-Small sizes (12 layers, width 384, 6 heads, MLP 1536; SmallStem 32-96-192-384) for a GPU.
#   uv run lerobot-train --config_path=safety_layer/configs/policy/octo-small.yaml \
#       --dataset.repo_id=local/bowl_expert --dataset.root=datasets/bowl_expert
# The wrist camera is tokenised at 128x128 (8x8 tokens, as Octo's wrist tokenizer), the scene too.
dataset:
  repo_id: local/bowl_expert
  root: datasets/bowl_expert
  video_backend: torchcodec
policy:
  type: octo
  device: cuda
  use_amp: false
  push_to_hub: false
  n_obs_steps: 2
  chunk_size: 4
  n_action_steps: 4
  execution: temporal_ensemble
  history_dropout: 0.5
  use_scene_camera: true
  use_proprio: true
  image_size: 128
  stem_features: [32, 96, 192, 384]
  language_max_length: 16
  dim_model: 384
  n_layers: 12
  n_heads: 6
  dim_feedforward: 1536
  diffusion_steps: 20
  head_hidden_dim: 256
  head_num_blocks: 3
  optimizer_lr: 0.0003
  optimizer_weight_decay: 0.1
  scheduler_warmup_steps: 2000
  scheduler_decay_steps: 50000
output_dir: outputs/train/octo-small
job_name: octo-small
seed: 1000
batch_size: 128
steps: 50000
num_workers: 8
log_freq: 200
save_freq: 10000
wandb:
  enable: false
