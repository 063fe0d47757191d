# Octo cpu-small: trains on a 2-core CPU in under an hour (lerobot-train TrainPipelineConfig).
#   uv run lerobot-train --config_path=safety_layer/configs/policy/octo-cpu-small.yaml \
#       --dataset.repo_id=local/bowl_expert --dataset.root=datasets/bowl_expert
# output_dir must not exist yet; pass --output_dir=... for a second run.
dataset:
  repo_id: local/bowl_expert
  root: datasets/bowl_expert
  video_backend: torchcodec
policy:
  type: octo
  device: cpu
  push_to_hub: false
  # One observation step: with a 2-step window a short CPU run learned to copy the motion in its history.
  n_obs_steps: 1
  chunk_size: 4
  n_action_steps: 4
  execution: temporal_ensemble
  history_dropout: 0.5
  use_scene_camera: true
  use_proprio: true
  # FiLM on the instruction in every stem stage: without it the 6000-step run reached the bowls but
  # picked the named one at chance level (20% nominal success).
  use_film: true
  # Permute the cameras' RGB channels and swap the instruction's colour words to match (75 % of
  # samples): with one instruction per training layout the policy otherwise recalls the target from
  # the layout (a probe of the FiLM run at 2500 steps: its first action did not change when the
  # instruction named another bowl).
  augment_colour_swap: 0.75
  image_size: 64
  stem_features: [16, 32, 64, 128]
  language_max_length: 16
  dim_model: 128
  n_layers: 3
  n_heads: 4
  dim_feedforward: 512
  diffusion_steps: 20
  head_hidden_dim: 256
  head_num_blocks: 3
  optimizer_lr: 0.0003
  scheduler_warmup_steps: 300
  scheduler_decay_steps: 10000
output_dir: outputs/train/octo-cpu-small
job_name: octo-cpu-small
seed: 1000
batch_size: 32
steps: 10000
num_workers: 1
log_freq: 100
save_freq: 2500
wandb:
  enable: false
