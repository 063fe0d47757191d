# LeRobot's own `diffusion` policy on the bowl data, sized for a 2-core CPU: the second, unrelated
# policy type for the safety-layer evaluation. No pretrained backbone (no download offline).
# It has no language input: with the target colour varying per episode it can only guess the bowl,
# so for nominal success train it on one colour's episodes (--dataset.episodes=[...]).
#   uv run lerobot-train --config_path=safety_layer/configs/policy/diffusion-cpu-small.yaml \
#       --dataset.repo_id=local/bowl_expert --dataset.root=datasets/bowl_expert
dataset:
  repo_id: local/bowl_expert
  root: datasets/bowl_expert
  video_backend: torchcodec
policy:
  type: diffusion
  device: cpu
  push_to_hub: false
  n_obs_steps: 2
  horizon: 16
  n_action_steps: 8
  drop_n_last_frames: 7
  vision_backbone: resnet18
  pretrained_backbone_weights: null
  use_group_norm: true
  resize_shape: [96, 96]
  crop_ratio: 0.9
  spatial_softmax_num_keypoints: 32
  use_separate_rgb_encoder_per_camera: false
  down_dims: [64, 128, 256]
  diffusion_step_embed_dim: 64
  noise_scheduler_type: DDIM
  num_train_timesteps: 100
  num_inference_steps: 10
  optimizer_lr: 0.0003
  scheduler_warmup_steps: 300
output_dir: outputs/train/diffusion-cpu-small
job_name: diffusion-cpu-small
seed: 1000
batch_size: 32
steps: 6000
num_workers: 1
log_freq: 100
save_freq: 2000
wandb:
  enable: false
