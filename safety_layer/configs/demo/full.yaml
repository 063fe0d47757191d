# safety-demo --preset=full: the full-size schedule behind the README's results (eval/reproduce.sh's
# sizes): 200 expert demos, octo-cpu-small's 10,000 steps, 100 nominal rollouts, the recommended
# detector, and bowl-v1's nominal and paper suites (100 episodes each, with the oracle). Many hours on
# 2 CPU cores.
output_dir: outputs/demo_full
env_type: bowl
seed: 0
n_expert_episodes: 200
policy_config: octo-cpu-small
n_nominal_rollouts: 100
n_anomalous_rollouts: 40
anomalies: paper
detector_config: cpu-small-bowl
detector_camera_keys: [observation.images.wrist, observation.images.scene]
detector_motion_camera_key: observation.images.scene
detector_false_alarm_rate: 0.01
detector_rollout_false_alarm_rate: 0.05
# The README's results' operating point.
detector_threshold: conformal
success_model_config: fit_success_model_bowl
protocol: bowl-v1
bench_suites: [nominal, paper]
replay_instructive: true
