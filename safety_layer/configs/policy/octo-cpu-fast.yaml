# Octo cpu-fast: cpu-small's architecture on a short schedule (lerobot-train TrainPipelineConfig);
# what `safety-demo` trains. Why each setting: docs/decisions/0025-fast-training.md.
#   uv run lerobot-train --config_path=safety_layer/configs/policy/octo-cpu-fast.yaml \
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
  # The same network as octo-cpu-small.yaml (see its comments for n_obs_steps, use_film, colour swap).
  n_obs_steps: 1
  chunk_size: 4
  n_action_steps: 4
  execution: temporal_ensemble
  history_dropout: 0.5
  use_scene_camera: true
  use_proprio: true
  use_film: true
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
  # One intra-op thread: the data worker decodes video on the second core.
  num_threads: 1
  # Four (step, noise) draws per readout: the head is cheap beside the backbone pass.
  diffusion_noise_samples: 4
  # A short schedule at a higher peak rate, decayed to its end.
  optimizer_lr: 0.0008
  scheduler_warmup_steps: 200
  scheduler_decay_steps: 3000
output_dir: outputs/train/octo-cpu-fast
job_name: octo-cpu-fast
seed: 1000
batch_size: 32
steps: 3000
num_workers: 1
log_freq: 100
save_freq: 1000
wandb:
  enable: false
