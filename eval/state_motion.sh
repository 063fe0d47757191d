#!/usr/bin/env bash
# One policy with the preset's detector and with the same detector's temporal member conditioned on the
# robot state (--motion.state_key), trained alike on the same splits, each evaluated with the layer on the
# same seed sets, paired episode by episode.
#   bash eval/state_motion.sh act|octo
#   VARIANTS="preset state_sharpness" bash eval/state_motion.sh octo   # state + a sharpness member
#   DETECTION_STRIDE=2 VARIANTS=state_sharpness bash eval/state_motion.sh octo   # into VARIANT_stride2/
# after `bash eval/record_datasets.sh`. Trains the policy when its checkpoint is missing; every step is
# skipped when its output exists, so a rerun resumes. Then:
#   uv run python eval/pooled_table.py outputs/safety_eval_POLICY/VARIANT --baseline outputs/safety_eval_POLICY/preset
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
POLICY=${1:?act or octo}
case $POLICY in
    # ACT has no language input: it is told the target by the env.
    act) CKPT=outputs/train/act-cpu-small/checkpoints/001000/pretrained_model
         ENV_ARGS=(--env.target_colour=blue); LAYER_ARGS=() ;;
    # octo resumes poorly from where the layer stopped it (README, "Safety layer").
    octo) CKPT=outputs/train/octo-cpu-small/checkpoints/010000/pretrained_model
          ENV_ARGS=(); LAYER_ARGS=(--hand_back_from_start=true) ;;
    *) echo "unknown policy $POLICY: act or octo" >&2; exit 2 ;;
esac
OUT=${OUT:-outputs/safety_eval_$POLICY}
SEEDS=${SEEDS:-200000 300000 400000}
VARIANTS=${VARIANTS:-preset state}
DETECTION_STRIDE=${DETECTION_STRIDE:-1}  # the layer's runs of a stride other than 1 go to VARIANT_strideN/
RUNS_SUFFIX=$([[ $DETECTION_STRIDE == 1 ]] || echo "_stride$DETECTION_STRIDE")
STATE_ARGS=(--motion.state_key=observation.state --motion.state_indices='[0,1,2,6]' --motion.state_weight=4)
declare -A VARIANT_ARGS=([preset]="" [state]="${STATE_ARGS[*]}"
                         [state_sharpness]="${STATE_ARGS[*]} --sharpness.camera_key=observation.images.wrist")
for variant in $VARIANTS; do
    [[ -v "VARIANT_ARGS[$variant]" ]] || { echo "unknown variant $variant: ${!VARIANT_ARGS[*]}" >&2; exit 2; }
done
mkdir -p "$OUT"
if [[ ! -d "$CKPT" ]]; then
    uv run lerobot-train --config_path="safety_layer/configs/policy/$POLICY-cpu-small.yaml" > "$OUT/train.log" 2>&1
fi
if [[ ! -f "$OUT/success_model/.done" ]]; then  # nominal rollouts: the success model, and the detectors' bank
    rm -rf "$OUT/nominal_rollouts"
    uv run bowl-record --root="$OUT/nominal_rollouts" --policy.path="$CKPT" --n_episodes=100 --seed=50000 \
        --repo_id=local/policy_nominal "${ENV_ARGS[@]}" > "$OUT/record.log" 2>&1
    uv run safety-fit-success-model --config_path=safety_layer/configs/safety/fit_success_model_bowl.yaml \
        --dataset.repo_id=local/policy_nominal --dataset.root="$OUT/nominal_rollouts" \
        --output_dir="$OUT/success_model" > "$OUT/fit.log" 2>&1
    touch "$OUT/success_model/.done"
fi
train() {  # DETECTOR_DIR [extra flags]
    local dir=$1; shift
    [[ -f "$dir/multi_camera.json" ]] && return
    uv run safety-train-detector --config_path=safety_layer/configs/detector/cpu-small.yaml \
        --camera_keys='[observation.images.wrist,observation.images.scene]' \
        --motion.camera_key=observation.images.scene "$@" \
        --dataset.repo_id=local/bowl_expert --dataset.root=datasets/bowl_expert \
        --rollouts.repo_id=local/policy_nominal --rollouts.root="$OUT/nominal_rollouts" \
        --threshold.calibration_fraction=0.5 \
        --val.repo_id=local/bowl_expert_paper_val --val.root=datasets/bowl_expert_paper_val \
        --test.repo_id=local/bowl_expert_paper_test --test.root=datasets/bowl_expert_paper_test \
        --progress=false --output_dir="$dir" > "$dir.log" 2>&1
}
for variant in $VARIANTS; do  # side by side; no variant's flags hold spaces or quotes
    read -ra flags <<< "${VARIANT_ARGS[$variant]}"
    train "outputs/detector_${POLICY}_$variant" "${flags[@]}" &
done
wait

run() {  # DIR [safety-eval flags...]
    local dir=$1; shift
    [[ -f "$dir/eval_info.json" ]] && return
    mkdir -p "$dir"
    uv run safety-eval --policy.path="$CKPT" --env.type=bowl "${ENV_ARGS[@]}" --eval.n_episodes=50 \
        --output_dir="$dir" "$@" > "$dir.log" 2>&1
}
with_layer() {  # CONDITION: the variants' detectors side by side on every seed set
    for seed in $SEEDS; do
        for variant in $VARIANTS; do
            layer=(--seed="$seed" --safety=true --detector.path="outputs/detector_${POLICY}_$variant"
                   --detector.threshold=conformal --success_model.path="$OUT/success_model" "${LAYER_ARGS[@]}"
                   --detection_stride="$DETECTION_STRIDE")
            [[ $1 == paper_with ]] && layer+=(--anomalies=paper)
            run "$OUT/$variant$RUNS_SUFFIX/seed_$seed/$1" "${layer[@]}" &
        done
        wait
    done
}
with_layer paper_with  # first: the comparison this script is for
for seed in $SEEDS; do  # without the layer: shared by both
    run "$OUT/without/seed_$seed/nominal" --seed="$seed" --safety=false &
    run "$OUT/without/seed_$seed/paper_without" --seed="$seed" --safety=false --anomalies=paper
    wait
    for variant in $VARIANTS; do  # pooled_table.py reads all four conditions from one folder
        for cond in nominal paper_without; do
            ln -sfn "$(realpath "$OUT/without/seed_$seed/$cond")" "$OUT/$variant$RUNS_SUFFIX/seed_$seed/$cond"
        done
    done
done
with_layer nominal_with
