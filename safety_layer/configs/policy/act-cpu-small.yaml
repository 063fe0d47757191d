# LeRobot's own `act` policy on the bowl data, sized for a 2-core CPU: the second, unrelated policy
# type for the safety-layer evaluation (LeRobot's `diffusion` is in diffusion-cpu-small.yaml, slower
# to train on a CPU). No pretrained backbone (offline).
# Only the wrist camera and the state are inputs (a ResNet-18 per camera dominates CPU time).
# It has no language input: with the target colour varying per episode it could only guess the bowl,
# so it is trained on the blue-bowl episodes and evaluated with --env.target_colour=blue.
#   uv run lerobot-train --config_path=safety_layer/configs/policy/act-cpu-small.yaml
dataset:
  repo_id: local/bowl_expert
  root: datasets/bowl_expert
  video_backend: torchcodec
  # The 74 episodes of `bowl-record --root=datasets/bowl_expert --n_episodes=200 --seed=0` whose
  # instruction names the blue bowl (meta/bowl_episodes.jsonl, target_colour == "blue").
  episodes: [0, 2, 3, 4, 5, 7, 8, 10, 13, 15, 17, 18, 20, 22, 26, 29, 32, 33, 39, 44, 45, 50, 52, 53, 55, 59, 66, 67, 71, 72, 73, 78, 80, 82, 83, 85, 86, 89, 91, 93, 96, 99, 100, 104, 122, 124, 128, 130, 132, 134, 136, 143, 146, 151, 152, 153, 156, 159, 161, 166, 167, 169, 170, 171, 173, 175, 177, 179, 181, 182, 183, 192, 194, 197]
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
# 1000 steps (16k samples) already succeed on the single task; ACT has no LR schedule, so a longer
# run's step-1000 checkpoint is the same model.
steps: 1000
num_workers: 1
log_freq: 100
save_freq: 1000
wandb:
  enable: false
