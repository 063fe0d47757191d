#!/usr/bin/env bash
# ACT with the preset's detector and with the same detector's temporal member conditioned on the robot state
# (--motion.state_key), trained alike on the same splits, each evaluated with the layer on the same seed sets.
#   bash eval/results/act/state_motion/run.sh
# after `bash eval/record_datasets.sh` and `uv run lerobot-train --config_path=configs/policy/act-cpu-small.yaml`.
# Every step is skipped when its output exists, so a rerun resumes.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
CKPT=outputs/train/act-cpu-small/checkpoints/001000/pretrained_model
OUT=${OUT:-outputs/safety_eval_act}
SEEDS=${SEEDS:-200000 300000 400000}
STATE_ARGS=(--motion.state_key=observation.state --motion.state_indices='[0,1,2,6]' --motion.state_weight=4)
mkdir -p "$OUT"
if [[ ! -f "$OUT/success_model/.done" ]]; then  # ACT's nominal rollouts: its success model, and its detectors' bank
    rm -rf "$OUT/nominal_rollouts"
    uv run bowl-record --root="$OUT/nominal_rollouts" --policy.path="$CKPT" --n_episodes=100 --seed=50000 \
        --repo_id=local/policy_nominal --env.target_colour=blue > "$OUT/record.log" 2>&1
    uv run safety-fit-success-model --config_path=configs/safety/fit_success_model_bowl.yaml \
        --dataset.repo_id=local/policy_nominal --dataset.root="$OUT/nominal_rollouts" \
        --output_dir="$OUT/success_model" > "$OUT/fit.log" 2>&1
    touch "$OUT/success_model/.done"
fi
train() {  # DETECTOR_DIR [extra flags]
    local dir=$1; shift
    [[ -f "$dir/multi_camera.json" ]] && return
    uv run safety-train-detector --config_path=configs/detector/cpu-small.yaml \
        --camera_keys='[observation.images.wrist,observation.images.scene]' \
        --motion.camera_key=observation.images.scene "$@" \
        --dataset.repo_id=local/bowl_expert --dataset.root=datasets/bowl_expert \
        --rollouts.repo_id=local/policy_nominal --rollouts.root="$OUT/nominal_rollouts" \
        --threshold.calibration_fraction=0.5 \
        --val.repo_id=local/bowl_expert_paper_val --val.root=datasets/bowl_expert_paper_val \
        --test.repo_id=local/bowl_expert_paper_test --test.root=datasets/bowl_expert_paper_test \
        --progress=false --output_dir="$dir" > "$dir.log" 2>&1
}
train outputs/detector_act_preset &
train outputs/detector_act_state "${STATE_ARGS[@]}"
wait

run() {  # DIR [safety-eval flags...]
    local dir=$1; shift
    [[ -f "$dir/eval_info.json" ]] && return
    mkdir -p "$dir"
    uv run safety-eval --policy.path="$CKPT" --env.type=bowl --env.target_colour=blue --eval.n_episodes=50 \
        --output_dir="$dir" "$@" > "$dir.log" 2>&1
}
for condition in paper_with nominal_with; do  # the two detectors side by side, paired episode by episode
    for seed in $SEEDS; do
        for variant in preset state; do
            layer=(--seed="$seed" --safety=true --detector.path="outputs/detector_act_$variant"
                   --detector.threshold=conformal --success_model.path="$OUT/success_model")
            [[ $condition == paper_with ]] && layer+=(--anomalies=paper)
            run "$OUT/$variant/seed_$seed/$condition" "${layer[@]}" &
        done
        wait
    done
done
for seed in $SEEDS; do  # without the layer: shared by both
    run "$OUT/without/seed_$seed/nominal" --seed="$seed" --safety=false &
    run "$OUT/without/seed_$seed/paper_without" --seed="$seed" --safety=false --anomalies=paper
    wait
    for variant in preset state; do  # pooled_table.py reads all four conditions from one folder
        for cond in nominal paper_without; do
            ln -sfn "$(realpath "$OUT/without/seed_$seed/$cond")" "$OUT/$variant/seed_$seed/$cond"
        done
    done
done
