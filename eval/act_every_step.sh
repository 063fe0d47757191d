#!/usr/bin/env bash
# ACT querying its model on every step with temporal ensembling (as the ACT paper runs it:
# n_action_steps=1, temporal_ensemble_coeff=0.01; the same checkpoint), evaluated in all four conditions
# with ACT's recommended detector scoring every frame, on the seed sets of the other ACT runs.
#   bash eval/act_every_step.sh
# after `VARIANTS=state_sharpness bash eval/state_motion.sh act` (ACT's checkpoint, detector and success
# model). Every run is skipped when its output exists. Then:
#   uv run python eval/pooled_table.py outputs/safety_eval_act_every_step
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
CKPT=outputs/train/act-cpu-small/checkpoints/001000/pretrained_model
OUT=${OUT:-outputs/safety_eval_act_every_step}
SEEDS=${SEEDS:-200000 300000 400000}
POLICY_ARGS=(--policy.n_action_steps=1 --policy.temporal_ensemble_coeff=0.01 --env.target_colour=blue)
LAYER=(--safety=true --detector.path=outputs/detector_act_state_sharpness --detector.threshold=conformal
       --success_model.path=outputs/safety_eval_act/success_model --detection_stride=1)
for seed in $SEEDS; do
    for cond in paper_with nominal paper_without nominal_with; do
        dir=$OUT/seed_$seed/$cond
        [[ -f "$dir/eval_info.json" ]] && continue
        mkdir -p "$dir"
        case $cond in
            paper_with) args=("${LAYER[@]}" --anomalies=paper) ;;
            nominal_with) args=("${LAYER[@]}") ;;
            paper_without) args=(--safety=false --anomalies=paper) ;;
            nominal) args=(--safety=false) ;;
        esac
        uv run safety-eval --policy.path="$CKPT" --env.type=bowl "${POLICY_ARGS[@]}" --eval.n_episodes=50 \
            --seed="$seed" "${args[@]}" --output_dir="$dir" > "$dir.log" 2>&1
    done
done
