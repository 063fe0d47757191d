# ppo-train preset: stable-baselines3 PPO on the door env's state (docs/decisions/0023-ppo-policy.md).
#   uv run --frozen python -m lerobot_policy_ppo.train \
#       --config_path=safety_layer/configs/policy/ppo-door.yaml --output_dir=outputs/ppo_door
# Checkpoints: OUTPUT_DIR/checkpoints/{best,last}/pretrained_model (--policy.path= of safety-eval).
env:
  type: door
  # No rendering: the policy sees observation.state and the handle estimate only.
  obs_type: state
  # Progress toward the handle, +10 on a grasp, -5 on a collision (the env's own shaping).
  reward_type: dense
policy:
  observation_keys: [observation.state, observation.environment_state]
  # dx, dy, dz and the gripper; the rotations stay 0 (the fingers keep the start orientation, down).
  controlled_action_indices: [0, 1, 2, 6]
  fixed_action_value: 0.0
  pi_layers: [256, 256]
  vf_layers: [256, 256]
  activation: tanh
  log_std_init: -0.5
  normalize_observations: true
  clip_observations: 10.0
  device: cpu
ppo:
  # An upper bound: max_train_s ends the run first on the shared 2-core machine.
  total_timesteps: 1000000
  learning_rate: 0.0003
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
# Development seeds for the periodic evaluation (1000000..1000019); measure on other seeds.
eval:
  every_steps: 25000
  n_episodes: 20
  seed: 1000000
  # Stop at the first evaluation with all 20 successes (100k steps, 158 s on an idle machine, 2026-12-22).
  stop_at_success_rate: 1.0
n_envs: 4
vec_env: subproc
normalize_reward: true
seed: 0
progress_bar: true
torch_threads: 1
# 27 min of training, so that the whole command (imports, the final evaluation) stays within 30 min.
max_train_s: 1620
