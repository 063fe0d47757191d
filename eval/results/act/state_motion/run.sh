#!/usr/bin/env bash
# ACT with the preset's detector and with the same detector's temporal member conditioned on the robot state
# (--motion.state_key), trained alike on the same splits, each evaluated with the layer on the same seed sets.
#   bash eval/results/act/state_motion/run.sh
# after `bash eval/record_datasets.sh`, `uv run lerobot-train --config_path=configs/policy/act-cpu-small.yaml`
# and ACT's nominal rollouts and success model (the first steps of eval/run_safety_evaluation.sh with
# OUT=outputs/safety_eval_act N_ROLLOUTS=100 ENV_ARGS=--env.target_colour=blue).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
CKPT=outputs/train/act-cpu-small/checkpoints/001000/pretrained_model
OUT=${OUT:-outputs/safety_eval_act}
SEEDS=${SEEDS:-200000 300000 400000}
STATE_ARGS=(--motion.state_key=observation.state --motion.state_indices='[0,1,2,6]' --motion.state_weight=4)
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
