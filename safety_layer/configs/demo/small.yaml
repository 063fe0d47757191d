# safety-demo's default schedule (DemoConfig, safety_layer/demo/config.py): every step small enough for
# a 2-core CPU; why each size is what it is: docs/decisions/0028-demo-schedule.md.
output_dir: outputs/demo
env_type: bowl
# One target bowl: ACT takes no instruction (act-cpu-fast.yaml).
env_flags: [--env.target_colour=blue]
seed: 0
n_expert_episodes: 60
policy_config: act-cpu-fast
n_nominal_rollouts: 30
n_anomalous_rollouts: 20
anomalies: paper
detector_config: cpu-fast
detector_camera_keys: [observation.images.wrist, observation.images.scene]
detector_motion_camera_key: observation.images.scene
detector_false_alarm_rate: 0.02
# At most about 1 in 10 nominal episodes alarmed: the per-episode conformal point, from the 12-14
# held-out successful rollouts (docs/decisions/0029-demo-threshold.md).
detector_rollout_false_alarm_rate: 0.1
detector_threshold: conformal_rollout
success_model_config: fit_success_model_bowl
protocol: demo-v2
replay_instructive: true
