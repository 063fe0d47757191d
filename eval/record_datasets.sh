#!/usr/bin/env bash
# Records the scripted-expert datasets behind the README's policy and detector numbers (lossless video,
# the recorder's default), two recordings at a time on a 2-core machine. Existing folders are kept.
# The labelled sets use the fixed-onset suite they were first recorded with, so the detector numbers
# in the README reproduce; late anomalies (after the release) are still anomalies to a detector.
#   bash eval/record_datasets.sh [ROOT=datasets]
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${1:-datasets}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1

record() {  # NAME N_EPISODES SEED [EXTRA...]
    local name=$1 n=$2 seed=$3
    shift 3
    if [[ -d "$ROOT/$name" ]]; then echo "[kept] $ROOT/$name"; return; fi
    uv run bowl-record --root="$ROOT/$name" --repo_id="local/$name" --n_episodes="$n" --seed="$seed" "$@" \
        > "$ROOT/$name.log" 2>&1
    tail -n 1 "$ROOT/$name.log"
}
mkdir -p "$ROOT"
record bowl_expert 200 0 &                                             # policy training and the bank
record bowl_expert_paper_val 80 10000 --anomalies=paper_fixed_onset     # picks the max-F1 threshold
wait
record bowl_expert_paper_test 40 20000 --anomalies=paper_fixed_onset &  # held-out detector metrics
record bowl_expert_nominal_test 40 30000                                # nominal frames for unseen types
wait
record bowl_expert_unseen_test 30 40000 --anomalies=unseen              # types never used for a threshold
