#!/usr/bin/env bash
# The evaluation behind the README's safety-layer numbers (Tables IV and V) for one policy checkpoint
# and one detector. Each job is single-threaded; two run at a time on a 2-core machine.
#   bash eval/run_safety_evaluation.sh CKPT DETECTOR [N_EPISODES]
# Environment: OUT (output folder, default outputs/safety_eval), ENV_ARGS (extra --env.* flags, e.g.
# "--env.target_colour=blue" for a policy without language input), POLICY_EVAL=1 to also run
# eval/policy_eval.py (instruction following and held-out phrasings, for language-conditioned policies),
# N_ROLLOUTS (nominal policy rollouts recorded for the success model and the detector, default N_EPISODES),
# TRAIN_DETECTOR=1 to first train DETECTOR (safety_layer/configs/detector/cpu-small.yaml) on datasets/bowl_expert plus
# those rollouts, which also calibrate its threshold (DETECTOR_ARGS: extra safety-train-detector flags).
# LAYER_ARGS: extra safety-eval flags for the two conditions with the layer (e.g. "--hand_back_from_start=true",
# which the README's octo rows use).
# SEEDS: the seed sets of Table IV, one column each (default 200000; the README's table: 200000 300000 400000),
# written to $OUT/seed_S/{nominal,paper_without,paper_with,nominal_with} and $OUT/seed_S/tables.md.
set -euo pipefail
cd "$(dirname "$0")/.."
CKPT=${1:?policy checkpoint (.../pretrained_model)}
DET=${2:?detector directory}
N=${3:-50}
OUT=${OUT:-outputs/safety_eval}
N_ROLLOUTS=${N_ROLLOUTS:-$N}
read -r -a env_args <<< "${ENV_ARGS:-}"
read -r -a detector_args <<< "${DETECTOR_ARGS:-}"
read -r -a layer_args <<< "${LAYER_ARGS:-}"
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
mkdir -p "$OUT"

# Nominal success, instruction following, held-out phrasings (3 runs per seeded scene) ...
if [[ "${POLICY_EVAL:-0}" == 1 ]]; then
    uv run python eval/policy_eval.py --policy_path="$CKPT" --n_episodes="$N" --seed=100000 \
        --output="$OUT/policy_eval.json" > "$OUT/policy_eval.log" 2>&1 &
fi
# ... while nominal policy rollouts are recorded for the success model.
rm -rf "$OUT/nominal_rollouts"
uv run bowl-record --root="$OUT/nominal_rollouts" --policy.path="$CKPT" --n_episodes="$N_ROLLOUTS" --seed=50000 \
    --repo_id=local/policy_nominal "${env_args[@]}" > "$OUT/record.log" 2>&1
uv run safety-fit-success-model --config_path=safety_layer/configs/safety/fit_success_model_bowl.yaml \
    --dataset.repo_id=local/policy_nominal --dataset.root="$OUT/nominal_rollouts" \
    --output_dir="$OUT/success_model" > "$OUT/fit.log" 2>&1
wait
if [[ "${TRAIN_DETECTOR:-0}" == 1 ]]; then
    uv run safety-train-detector --config_path=safety_layer/configs/detector/cpu-small.yaml \
        --dataset.repo_id=local/bowl_expert --dataset.root=datasets/bowl_expert \
        --rollouts.repo_id=local/policy_nominal --rollouts.root="$OUT/nominal_rollouts" \
        --threshold.calibration_fraction=0.5 \
        --val.repo_id=local/bowl_expert_paper_val --val.root=datasets/bowl_expert_paper_val \
        --test.repo_id=local/bowl_expert_paper_test --test.root=datasets/bowl_expert_paper_test \
        "${detector_args[@]}" --output_dir="$DET" > "$OUT/detector.log" 2>&1
fi

# Table IV: the same seeds for every condition.
for seed in ${SEEDS:-200000}; do
    dir="$OUT/seed_$seed"
    mkdir -p "$dir"
    common=(--policy.path="$CKPT" --env.type=bowl "${env_args[@]}" --eval.n_episodes="$N" --seed="$seed")
    with_layer=(--safety=true --detector.path="$DET" --detector.threshold=conformal
                --success_model.path="$OUT/success_model" "${layer_args[@]}")
    uv run safety-eval "${common[@]}" --safety=false --output_dir="$dir/nominal" > "$dir/nominal.log" 2>&1 &
    uv run safety-eval "${common[@]}" --safety=false --anomalies=paper --output_dir="$dir/paper_without" \
        > "$dir/paper_without.log" 2>&1
    wait
    uv run safety-eval "${common[@]}" "${with_layer[@]}" --anomalies=paper --output_dir="$dir/paper_with" \
        > "$dir/paper_with.log" 2>&1 &
    uv run safety-eval "${common[@]}" "${with_layer[@]}" --output_dir="$dir/nominal_with" > "$dir/nominal_with.log" 2>&1
    wait
    uv run python -c "
import json
from safety_layer.cli.eval import markdown_tables
runs = ['nominal', 'paper_without', 'paper_with', 'nominal_with']
infos = [json.load(open(f'$dir/{r}/eval_info.json')) for r in runs]
print(markdown_tables(infos))
" | tee "$dir/tables.md"
done
