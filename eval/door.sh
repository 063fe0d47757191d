#!/usr/bin/env bash
# The door task's numbers (docs/door.md): PPO trained on the door's state, the detector and the success
# model built from its own rollouts, and the door-v1 benchmark (no layer, the layer, an oracle, a blind
# pause) on paired seeds.
#   bash eval/door.sh                  # about 10-12 min on 2 cores; SPLIT=test once per reported result
#   DRY_RUN=1 bash eval/door.sh        # print every command, run none
# Steps: ppo-train (ppo-door.yaml: stops at the first periodic evaluation with 20/20 successes) -> 80
# nominal rollouts of its best checkpoint (the detector's bank and calibration, the success model's
# start states) and 40 + 40 `paper` rollouts (the detector's validation and held-out test frames: the
# guarded policy's own, docs/decisions/0030-gripper-start.md) -> the success model -> the
# detector (cpu-small-door, random-init trunk) -> safety-bench --protocol=door-v1 at the per-frame
# conformal point. Environment: OUT (default outputs/door), SPLIT (dev). Every step is skipped when
# its output exists, so a rerun resumes.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
DRY_RUN=${DRY_RUN:-0}
OUT=${OUT:-outputs/door}
SPLIT=${SPLIT:-dev}

# shellcheck source=eval/step.sh
source eval/step.sh

step_marked "$OUT/ppo/.done" "$OUT/ppo.log" uv run python -m lerobot_policy_ppo.train \
    --config_path=safety_layer/configs/policy/ppo-door.yaml --output_dir="$OUT/ppo" --progress_bar=false
CKPT=$OUT/ppo/checkpoints/best/pretrained_model

record() {  # NAME N_EPISODES SEED [door-record flags...]: rollouts of the PPO checkpoint
    local name=$1 n=$2 seed=$3
    shift 3
    step "$OUT/datasets/$name/meta/info.json" "$OUT/datasets/$name.log" env OMP_NUM_THREADS=1 uv run door-record \
        --root="$OUT/datasets/$name" --repo_id="local/$name" --policy.path="$CKPT" --n_episodes="$n" \
        --seed="$seed" "$@"
}
# Two at a time, one per core.
record door_ppo_nominal 80 4000000 &
{ record door_ppo_paper_val 40 4100000 --anomalies=paper; record door_ppo_paper_test 40 4200000 --anomalies=paper; } &
wait %1 && wait %2

DATA=$OUT/datasets
step "$OUT/success_model/success_model.json" "$OUT/success_model.log" uv run safety-fit-success-model \
    --config_path=fit_success_model_door --dataset.repo_id=local/door_ppo_nominal \
    --dataset.root="$DATA/door_ppo_nominal" --output_dir="$OUT/success_model"
step "$OUT/detector/report.json" "$OUT/detector.log" uv run safety-train-detector \
    --config_path=safety_layer/configs/detector/cpu-small-door.yaml --dino.enabled=false \
    --dataset.repo_id=local/door_ppo_nominal --dataset.root="$DATA/door_ppo_nominal" \
    --val.repo_id=local/door_ppo_paper_val --val.root="$DATA/door_ppo_paper_val" \
    --test.repo_id=local/door_ppo_paper_test --test.root="$DATA/door_ppo_paper_test" \
    --threshold.calibration_fraction=0.5 --output_dir="$OUT/detector"
step "$OUT/bench_$SPLIT/report.md" "$OUT/bench_$SPLIT.log" uv run safety-bench --protocol=door-v1 \
    --split="$SPLIT" --workers=2 --output_dir="$OUT/bench_$SPLIT" --policy.path="$CKPT" \
    --detector.path="$OUT/detector" --detector.threshold=conformal --success_model.path="$OUT/success_model"
[[ $DRY_RUN == 1 ]] || echo "report: $OUT/bench_$SPLIT/report.md, detector: $OUT/detector/report.md"
