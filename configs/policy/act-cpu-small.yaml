# LeRobot's own `act` policy on the bowl data, sized for a 2-core CPU: the second, unrelated policy
# type for the safety-layer evaluation, trainable with the installed packages (LeRobot's `diffusion`
# needs the `diffusers` extra; see diffusion-cpu-small.yaml). No pretrained backbone (offline).
# Only the wrist camera and the state are inputs (a ResNet-18 per camera dominates CPU time).
# It has no language input: with the target colour varying per episode it can only guess the bowl,
# so for nominal success train it on one colour's episodes (--dataset.episodes=[...]).
#   uv run lerobot-train --config_path=configs/policy/act-cpu-small.yaml \
#       --dataset.repo_id=local/bowl_expert --dataset.root=datasets/bowl_expert
dataset:
  repo_id: local/bowl_expert
  root: datasets/bowl_expert
  video_backend: torchcodec
policy:
  type: act
  device: cpu
  push_to_hub: false
  input_features:
    observation.images.wrist: {type: VISUAL, shape: [3, 128, 128]}
    observation.state: {type: STATE, shape: [14]}
  chunk_size: 20
  n_action_steps: 10
  vision_backbone: resnet18
  pretrained_backbone_weights: null
  dim_model: 256
  n_heads: 4
  dim_feedforward: 1024
  n_encoder_layers: 2
  n_decoder_layers: 1
  use_vae: true
  n_vae_encoder_layers: 2
  kl_weight: 10.0
  dropout: 0.1
  optimizer_lr: 0.0001
  optimizer_lr_backbone: 0.0001
output_dir: outputs/train/act-cpu-small
job_name: act-cpu-small
seed: 1000
batch_size: 16
steps: 3000
num_workers: 1
log_freq: 100
save_freq: 1000
wandb:
  enable: false
