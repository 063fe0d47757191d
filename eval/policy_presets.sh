#!/usr/bin/env bash
# Each policy with its own safety preset (configs/safety/bowl_<policy>.yaml: the detection stride, counted
# in the policy's steps) and its recommended detector, on the seed sets the stride-1 runs used; the
# conditions without the layer are linked from those runs.
#   bash eval/policy_presets.sh act|octo
# after `VARIANTS=state_sharpness bash eval/state_motion.sh act` (ACT's detector, rollouts and success
# model, and the runs without the layer) or, for octo, after that script and octo's detector trained with
# configs/detector/cpu-small-bowl.yaml into outputs/detector_octo_rank_ratio (README, "Detector"). Every
# run is skipped when its output exists. Then:
#   uv run python eval/pooled_table.py outputs/safety_eval_POLICY/policy_preset --baseline BASELINE
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
POLICY=${1:?act or octo}
case $POLICY in
    act) CKPT=outputs/train/act-cpu-small/checkpoints/001000/pretrained_model
         DETECTOR=outputs/detector_act_state_sharpness; EXTRA=(--env.target_colour=blue) ;;
    octo) CKPT=outputs/train/octo-cpu-small/checkpoints/010000/pretrained_model
          DETECTOR=outputs/detector_octo_rank_ratio; EXTRA=(--hand_back_from_start=true) ;;
    *) echo "unknown policy $POLICY: act or octo" >&2; exit 2 ;;
esac
OUT=${OUT:-outputs/safety_eval_$POLICY}
SEEDS=${SEEDS:-200000 300000 400000}
for seed in $SEEDS; do
    dir=$OUT/policy_preset/seed_$seed
    mkdir -p "$dir"
    for cond in paper_with nominal_with; do
        [[ -f "$dir/$cond/eval_info.json" ]] && continue
        anomalies=(); [[ $cond == paper_with ]] && anomalies=(--anomalies=paper)
        uv run safety-eval --policy.path="$CKPT" --env.type=bowl --eval.n_episodes=50 --seed="$seed" \
            --safety=true --detector.path="$DETECTOR" --detector.threshold=conformal \
            --success_model.path="$OUT/success_model" "${EXTRA[@]}" "${anomalies[@]}" \
            --output_dir="$dir/$cond" > "$dir/$cond.log" 2>&1
    done
    for cond in nominal paper_without; do  # pooled_table.py reads all four conditions from one folder
        ln -sfn "$(realpath "$OUT/without/seed_$seed/$cond")" "$dir/$cond"
    done
done
