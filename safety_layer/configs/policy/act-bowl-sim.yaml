# LeRobot's `act` on the simulated robot's joint-space demos (`lerobot_robot_bowl_sim.joint_demos` of a
# one-bowl `bowl-record` dataset): act-cpu-fast's network and schedule, with the robot's 8 motor
# positions (7 joints and the gripper) as state and action. What eval/rollout_success.sh trains for the
# guarded-rollout success numbers (docs/rollout.md).
#   uv run lerobot-train --config_path=safety_layer/configs/policy/act-bowl-sim.yaml \
#       --dataset.repo_id=local/bowl_sim_joint --dataset.root=datasets/bowl_sim_joint
dataset:
  repo_id: local/bowl_sim_joint
  root: datasets/bowl_sim_joint
  video_backend: torchcodec
policy:
  type: act
  device: cpu
  push_to_hub: false
  input_features:
    observation.images.wrist: {type: VISUAL, shape: [3, 128, 128]}
    observation.state: {type: STATE, shape: [8]}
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
output_dir: outputs/train/act-bowl-sim
job_name: act-bowl-sim
seed: 1000
batch_size: 16
steps: 500
num_workers: 1
log_freq: 50
save_freq: 500
wandb:
  enable: false
