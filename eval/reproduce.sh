#!/usr/bin/env bash
# Reproduces the results table (eval/results/README.md) from a fresh clone, on CPU:
#   bash eval/reproduce.sh                     # octo, act_queue and act_every_step
#   bash eval/reproduce.sh octo                # one run: octo, act_queue or act_every_step
#   DRY_RUN=1 bash eval/reproduce.sh           # print every command, run none
# It records the scripted expert's datasets, trains each policy, records 100 nominal rollouts of it,
# fits the success model on them, trains the recommended detector (the cpu-small-bowl detector preset,
# docs/decisions/0001-detector-recipe.md and 0002-detector-members.md) on the expert's frames plus
# those rollouts, runs the four conditions of Table IV on every seed set (50 paired episodes each,
# docs/decisions/0010-paired-episodes.md) and pools them into OUT/RUN/pooled_table.md.
# ACT's two runs share one checkpoint and detector; ACT is told the target bowl (it has no language input).
# Environment: OUT (default outputs/reproduce), DATA (default datasets), SEEDS (default
# "200000 300000 400000"), N_EPISODES (default 50). Every step is skipped when its output exists, so a
# rerun resumes. One job runs at a time, single-threaded; it takes hours. On a 2-core machine, once the
# datasets exist, `bash eval/reproduce.sh octo` and `bash eval/reproduce.sh act_queue act_every_step`
# can run side by side.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
DRY_RUN=${DRY_RUN:-0}
OUT=${OUT:-outputs/reproduce}
DATA=${DATA:-datasets}
SEEDS=${SEEDS:-200000 300000 400000}
N_EPISODES=${N_EPISODES:-50}
RUNS=("$@")
[[ ${#RUNS[@]} -gt 0 ]] || RUNS=(octo act_queue act_every_step)

# shellcheck source=eval/step.sh
source eval/step.sh

record_expert() {  # NAME N_EPISODES SEED [bowl-record flags...]
    local name=$1 n=$2 seed=$3
    shift 3
    step "$DATA/$name/meta/info.json" "$DATA/$name.log" uv run bowl-record --root="$DATA/$name" \
        --repo_id="local/$name" --n_episodes="$n" --seed="$seed" "$@"
}

# The expert's datasets: policy training and the detector's bank, the detector's max-F1 threshold, its
# held-out metrics. The labelled sets use the fixed-onset suite (envs/bowl/lerobot_env_bowl/suites/).
record_expert bowl_expert 200 0
record_expert bowl_expert_paper_val 80 10000 --anomalies=paper_fixed_onset
record_expert bowl_expert_paper_test 40 20000 --anomalies=paper_fixed_onset

checkpoint() {  # POLICY: its last checkpoint of the shipped cpu-small recipe
    case $1 in
        octo) echo "$OUT/train/octo-cpu-small/checkpoints/010000/pretrained_model" ;;
        act) echo "$OUT/train/act-cpu-small/checkpoints/001000/pretrained_model" ;;
    esac
}

declare -A BUILT=()
build() {  # POLICY [env flags...]: checkpoint, nominal rollouts, success model and detector, once
    local policy=$1 dir="$OUT/$1"
    shift
    [[ -v "BUILT[$policy]" ]] && return
    BUILT[$policy]=1
    local ckpt
    ckpt=$(checkpoint "$policy")
    step "$ckpt" "$OUT/train/$policy.log" uv run lerobot-train \
        --config_path="safety_layer/configs/policy/$policy-cpu-small.yaml" \
        --dataset.root="$DATA/bowl_expert" --output_dir="$OUT/train/$policy-cpu-small"
    step "$dir/nominal_rollouts/meta/info.json" "$dir/record.log" uv run bowl-record \
        --root="$dir/nominal_rollouts" --policy.path="$ckpt" --n_episodes=100 --seed=50000 \
        --repo_id=local/policy_nominal "$@"
    step "$dir/success_model/success_model.json" "$dir/fit.log" uv run safety-fit-success-model \
        --config_path=safety_layer/configs/safety/fit_success_model_bowl.yaml \
        --dataset.repo_id=local/policy_nominal --dataset.root="$dir/nominal_rollouts" \
        --output_dir="$dir/success_model"
    step "$dir/detector/multi_camera.json" "$dir/detector.log" uv run safety-train-detector \
        --config_path=safety_layer/configs/detector/cpu-small-bowl.yaml \
        --dataset.repo_id=local/bowl_expert --dataset.root="$DATA/bowl_expert" \
        --rollouts.repo_id=local/policy_nominal --rollouts.root="$dir/nominal_rollouts" \
        --threshold.calibration_fraction=0.5 --compare_without_finetuning=true \
        --val.repo_id=local/bowl_expert_paper_val --val.root="$DATA/bowl_expert_paper_val" \
        --test.repo_id=local/bowl_expert_paper_test --test.root="$DATA/bowl_expert_paper_test" \
        --progress=false --output_dir="$dir/detector"
}

# The reported tables were measured with the ladder resuming after it gave up; the shipped default holds
# until reset (docs/decisions/0020-hold-until-reset.md).
RESUME=--layer.recovery.resume_after_give_up=true

table4() {  # RUN POLICY "policy and env flags" "layer flags": the four conditions per seed set, then the table
    local run=$1 policy=$2 dir="$OUT/$1" ckpt
    local -a policy_args layer_args
    read -ra policy_args <<< "$3"
    read -ra layer_args <<< "$4"
    ckpt=$(checkpoint "$policy")
    for seed in $SEEDS; do
        for cond in nominal paper_without paper_with nominal_with; do
            local -a args=(--safety=false)
            [[ $cond == *_with ]] && args=(--safety=true --detector.path="$OUT/$policy/detector"
                --detector.threshold=conformal --success_model.path="$OUT/$policy/success_model"
                "$RESUME" "${layer_args[@]}")
            [[ $cond == paper_* ]] && args+=(--anomalies=paper)
            local out="$dir/seed_$seed/$cond"
            step "$out/eval_info.json" "$out.log" uv run safety-eval --policy.path="$ckpt" --env.type=bowl \
                "${policy_args[@]}" --eval.n_episodes="$N_EPISODES" --seed="$seed" "${args[@]}" --output_dir="$out"
        done
    done
    step "" "$dir/pooled_table.md" uv run python eval/pooled_table.py "$dir"
}

for run in "${RUNS[@]}"; do
    case $run in
        # octo's preset (bowl_octo: every second idle frame, docs/decisions/0006-detection-stride.md);
        # octo resumes poorly where the layer stopped it, so the ladder hands back from the start pose
        # (docs/decisions/0009-recovery-ladder.md).
        octo) build octo
              table4 octo octo "" "--layer.recovery.hand_back_from_start=true" ;;
        act_queue) build act --env.target_colour=blue
                   table4 act_queue act "--env.target_colour=blue" "" ;;
        # ACT planning a chunk every step with temporal ensembling, as the ACT paper runs it.
        act_every_step) build act --env.target_colour=blue
                        table4 act_every_step act \
                            "--policy.n_action_steps=1 --policy.temporal_ensemble_coeff=0.01 --env.target_colour=blue" "" ;;
        *) echo "unknown run $run: octo, act_queue or act_every_step" >&2; exit 2 ;;
    esac
done
