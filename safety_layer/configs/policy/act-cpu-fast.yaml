# LeRobot's `act` on one target bowl, as act-cpu-small.yaml (see its comments) but for a dataset of
# that bowl only (`bowl-record --env.target_colour=blue`), and querying the model every step with
# temporal ensembling, the way its headline results ran (docs/decisions/0018-act-every-step.md).
# What `safety-demo` trains (docs/decisions/0028-demo-schedule.md).
#   uv run lerobot-train --config_path=safety_layer/configs/policy/act-cpu-fast.yaml \
#       --dataset.repo_id=local/bowl_expert_blue --dataset.root=datasets/bowl_expert_blue
dataset:
  repo_id: local/bowl_expert_blue
  root: datasets/bowl_expert_blue
  video_backend: torchcodec
policy:
  type: act
  device: cpu
  push_to_hub: false
  input_features:
    observation.images.wrist: {type: VISUAL, shape: [3, 128, 128]}
    observation.state: {type: STATE, shape: [14]}
  chunk_size: 20
  n_action_steps: 1
  temporal_ensemble_coeff: 0.01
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
output_dir: outputs/train/act-cpu-fast
job_name: act-cpu-fast
seed: 1000
batch_size: 16
# 500 steps (8k samples): 96 % of 50 nominal episodes (docs/decisions/0028-demo-schedule.md).
steps: 500
num_workers: 1
log_freq: 50
save_freq: 500
wandb:
  enable: false
