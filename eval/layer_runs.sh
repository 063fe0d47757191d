#!/usr/bin/env bash
# The safety layer's runs of this version, on the seed sets of the other runs (3 x 50 episodes):
#   bash eval/layer_runs.sh octo             # octo, its preset (safety_layer/configs/safety/bowl_octo.yaml: stride 2)
#   bash eval/layer_runs.sh act_stride10     # ACT popping its 10-action queue, scoring every 10th frame
#   bash eval/layer_runs.sh act_every_step   # ACT querying its model every step (temporal ensembling,
#                                            # as the ACT paper runs it), every frame scored
#   bash eval/layer_runs.sh act_every_step_stride2   # the same, every second frame scored
# act_every_step runs all four conditions; the others run those with the layer and link those without
# it: from act_every_step's runs for its stride-2 variant, else from
# `VARIANTS=state_sharpness bash eval/state_motion.sh act|octo`, which also builds the checkpoints,
# rollouts, success models and ACT's detector; octo's detector is trained with
# safety_layer/configs/detector/cpu-small-bowl.yaml into outputs/detector_octo_rank_ratio (README, "Detector").
# Every run is skipped when its output exists. Then:
#   uv run python eval/pooled_table.py outputs/safety_eval_POLICY/RUN [--baseline DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
ACT=outputs/train/act-cpu-small/checkpoints/001000/pretrained_model
ACT_LAYER=(--detector.path=outputs/detector_act_state_sharpness --success_model.path=outputs/safety_eval_act/success_model)
ACT_EVERY_STEP=(--policy.n_action_steps=1 --policy.temporal_ensemble_coeff=0.01 --env.target_colour=blue)
case ${1:?octo, act_stride10, act_every_step or act_every_step_stride2} in
    octo) CKPT=outputs/train/octo-cpu-small/checkpoints/010000/pretrained_model; DIR=outputs/safety_eval_octo/policy_preset
          POLICY_ARGS=(); CONDITIONS=(paper_with nominal_with); WITHOUT=outputs/safety_eval_octo/without
          LAYER=(--detector.path=outputs/detector_octo_rank_ratio --success_model.path=outputs/safety_eval_octo/success_model
                 --hand_back_from_start=true) ;;
    act_stride10) CKPT=$ACT; DIR=outputs/safety_eval_act/stride10; POLICY_ARGS=(--env.target_colour=blue)
                  CONDITIONS=(paper_with nominal_with); WITHOUT=outputs/safety_eval_act/without
                  LAYER=("${ACT_LAYER[@]}" --detection_stride=10) ;;
    act_every_step) CKPT=$ACT; DIR=outputs/safety_eval_act_every_step; WITHOUT=; POLICY_ARGS=("${ACT_EVERY_STEP[@]}")
                    CONDITIONS=(paper_with nominal paper_without nominal_with); LAYER=("${ACT_LAYER[@]}") ;;
    act_every_step_stride2) CKPT=$ACT; DIR=outputs/safety_eval_act_every_step_stride2; POLICY_ARGS=("${ACT_EVERY_STEP[@]}")
                            CONDITIONS=(paper_with nominal_with); WITHOUT=outputs/safety_eval_act_every_step
                            LAYER=("${ACT_LAYER[@]}" --detection_stride=2) ;;
    *) echo "unknown run $1: octo, act_stride10, act_every_step or act_every_step_stride2" >&2; exit 2 ;;
esac
for seed in ${SEEDS:-200000 300000 400000}; do
    for cond in "${CONDITIONS[@]}"; do
        out=$DIR/seed_$seed/$cond
        [[ -f "$out/eval_info.json" ]] && continue
        mkdir -p "$out"
        args=(--safety=true "${LAYER[@]}" --detector.threshold=conformal)
        [[ $cond == *_with ]] || args=(--safety=false)
        [[ $cond == paper_* ]] && args+=(--anomalies=paper)
        uv run safety-eval --policy.path="$CKPT" --env.type=bowl "${POLICY_ARGS[@]}" --eval.n_episodes=50 \
            --seed="$seed" "${args[@]}" --output_dir="$out" > "$out.log" 2>&1
    done
    if [[ -n $WITHOUT ]]; then  # pooled_table.py reads all four conditions from one folder
        for cond in nominal paper_without; do ln -sfn "$(realpath "$WITHOUT/seed_$seed/$cond")" "$DIR/seed_$seed/$cond"; done
    fi
done
