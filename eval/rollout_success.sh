#!/usr/bin/env bash
# The guarded-rollout success numbers (docs/rollout.md): a policy trained on the simulated robot's
# joint-space demos, guarded through LeRobot's rollout loop (`safety-rollout-episodes`, robot
# `bowl_sim`), nominal and `paper`, each without and with the layer, on the same seeds.
#   bash eval/rollout_success.sh                 # about 17 min on 2 cores once safety-demo has run
#   DRY_RUN=1 bash eval/rollout_success.sh       # print every command, run none
# From safety-demo's outputs (DEMO, default outputs/demo; run first when missing): its blue-bowl expert
# demos become joint-space demos, LeRobot's ACT trains on them (act-bowl-sim.yaml), the success model is
# fitted on their joints, and the detector (cpu-fast on both cameras, without the temporal member,
# which reads the end-effector state) takes its bank and thresholds from the expert demos and the demo
# policy's nominal rollouts (the same scene and cameras; the rollout loop records no outcomes to
# calibrate on). Then 4 x N_EPISODES episodes from SEED (default 8500000, used by nothing else) and the
# table (eval/rollout_success.py). Environment: OUT (default outputs/rollout_success), N_EPISODES (50).
# Every step is skipped when its output exists, so a rerun resumes.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
DRY_RUN=${DRY_RUN:-0}
DEMO=${DEMO:-outputs/demo}
OUT=${OUT:-outputs/rollout_success}
SEED=${SEED:-8500000}
N_EPISODES=${N_EPISODES:-50}

# shellcheck source=eval/step.sh
source eval/step.sh

step "$DEMO/datasets/nominal/.demo_done" "$OUT/demo.log" uv run safety-demo --output_dir="$DEMO" \
    --replay_instructive=false
step "$OUT/joint/meta/info.json" "$OUT/joint.log" uv run python -m lerobot_robot_bowl_sim.joint_demos \
    --src="$DEMO/datasets/expert" --dst="$OUT/joint"
CKPT=$OUT/train/checkpoints/last/pretrained_model
step "$CKPT/model.safetensors" "$OUT/train.log" uv run lerobot-train \
    --config_path=safety_layer/configs/policy/act-bowl-sim.yaml --dataset.root="$OUT/joint" \
    --output_dir="$OUT/train"
step "$OUT/success_model/success_model.json" "$OUT/success_model.log" uv run safety-fit-success-model \
    --dataset.repo_id=local/bowl_sim_joint --dataset.root="$OUT/joint" --ee_pos_state_indices='[0,1,2,3,4,5,6]' \
    --output_dir="$OUT/success_model"
# The demo's detector without its temporal member, at the demo's rates (docs/decisions/0029-demo-threshold.md).
step "$OUT/detector/report.json" "$OUT/detector.log" uv run safety-train-detector \
    --config_path=safety_layer/configs/detector/cpu-fast.yaml \
    --dataset.repo_id=local/demo_expert --dataset.root="$DEMO/datasets/expert" \
    --rollouts.repo_id=local/demo_nominal --rollouts.root="$DEMO/datasets/nominal" \
    --threshold.calibration_fraction=0.5 --val.repo_id=local/demo_anomalous --val.root="$DEMO/datasets/anomalous" \
    --threshold.false_alarm_rate=0.02 --threshold.rollout_false_alarm_rate=0.1 \
    --camera_keys='[observation.images.wrist,observation.images.scene]' --output_dir="$OUT/detector"

# The demos run at 10 fps: the robot and the preset run at 10, with per-tick bounds 3x the 30 fps ones
# (the same speeds); the detector's budget is 20 periods, since ticks run back to back in simulated time.
episodes() {  # SUITE with|without
    local suite=$1 layer=$2 anomalies=()
    [[ $suite == nominal ]] || anomalies=(--robot.anomalies="$suite")
    step "$OUT/episodes/$suite/$layer/episodes_info.json" "$OUT/episodes/$suite/$layer.log" \
        env OMP_NUM_THREADS=1 uv run safety-rollout-episodes --robot.type=bowl_sim --robot.fps=10 --fps=10 \
        --robot.target_colour=blue "${anomalies[@]}" --policy.path="$CKPT" --n_episodes="$N_EPISODES" \
        --seed="$SEED" --layer.layout.fps=10 --layer.layout.max_translation_per_step=0.15 \
        '--layer.envelope.max_step=[0.3,0.3,0.3,0.3,0.3,0.3,0.3]' --layer.detector_budget_periods=20 \
        --safety.enabled="$([[ $layer == with ]] && echo true || echo false)" \
        --safety.detector.path="$OUT/detector" --safety.detector.threshold=conformal_rollout \
        --safety.success_model.path="$OUT/success_model" --output_dir="$OUT/episodes/$suite/$layer"
}
# Two at a time, one per core, each on one thread.
{ episodes nominal without; episodes nominal with; } &
{ episodes paper without; episodes paper with; } &
wait %1 && wait %2
[[ $DRY_RUN == 1 ]] || uv run python eval/rollout_success.py "$OUT"
