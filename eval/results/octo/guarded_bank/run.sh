# The preset's detector with the frames of guarded `paper` rollouts (seeds 60000-60059 and 61000-61059,
# none of them an evaluation seed) added to its banks after each anomaly ended, evaluated like the
# preset (eval/results/octo/release_pause/pause_only) on the same eight seed sets. From the repo root:
#   bash eval/results/octo/guarded_bank/run.sh all_types                                  (about 60 min)
#   bash eval/results/octo/guarded_bank/run.sh restoring_only --exclude_types='[bowl_removed,bowl_moved]'
# The flags after NAME go to safety-extend-detector.
set -euo pipefail
export UV_PYTHON_DOWNLOADS=never MUJOCO_GL=egl HF_HUB_OFFLINE=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
name=$1; shift
CKPT=outputs/train/octo-cpu-small/checkpoints/last/pretrained_model
SM=outputs/safety_eval_octo/success_model
OUT=outputs/guarded; RESULTS=eval/results/octo/guarded_bank/$name; DET=$OUT/detector_$name
mkdir -p $OUT $RESULTS
guard=(--policy.path=$CKPT --env.type=bowl --safety=true --detector.path=outputs/detector_octo
       --detector.threshold=conformal --success_model.path=$SM --hand_back_from_start=true --anomalies=paper)
for part in a:60000 b:61000; do   # the two recordings run side by side
  rec=${part%%:*}; seed=${part##*:}
  [[ -d $OUT/paper_$rec ]] || uv run python eval/record_guarded.py --root=$OUT/paper_$rec \
      --repo_id=local/guarded_paper_$rec --n_episodes=60 --seed=$seed -- "${guard[@]}" > $OUT/$rec.log 2>&1 &
done
wait
# The detector's calibration episodes of its nominal rollouts (report.json) check its false-alarm rate.
calibration=$(uv run python -c "import json; print(json.load(open('outputs/detector_octo/report.json'))['splits']['calibration_episodes'])" | tr -d ' ')
uv run safety-extend-detector --detector.path=outputs/detector_octo --detector.threshold=conformal \
    --dataset.repo_id=local/guarded_paper_a --dataset.root=$OUT/paper_a --output_dir=${DET}_a --progress=false "$@"
uv run safety-extend-detector --detector.path=${DET}_a --detector.threshold=conformal \
    --dataset.repo_id=local/guarded_paper_b --dataset.root=$OUT/paper_b --output_dir=$DET \
    --check.repo_id=local/policy_nominal --check.root=outputs/safety_eval_octo/nominal_rollouts \
    --check.episodes="$calibration" \
    --test.repo_id=local/bowl_expert_paper_test --test.root=datasets/bowl_expert_paper_test \
    --compare_with=outputs/detector_octo --progress=false "$@"
cp ${DET}_a/extension.json $RESULTS/extension_a.json; cp $DET/extension.json $RESULTS/extension.json
for seed in 200000 300000 400000 500000 600000 700000 800000 900000; do
  dir=$RESULTS/seed_$seed; mkdir -p $dir
  for cond in nominal paper_without; do   # the layer plays no part: the preset's runs
    mkdir -p $dir/$cond; cp eval/results/octo/release_pause/pause_only/seed_$seed/$cond/eval_info.json $dir/$cond/
  done
  common=(--policy.path=$CKPT --env.type=bowl --eval.n_episodes=50 --seed=$seed --rerun=false --safety=true
          --detector.path=$DET --detector.threshold=conformal --success_model.path=$SM --hand_back_from_start=true)
  uv run safety-eval "${common[@]}" --anomalies=paper --output_dir=$OUT/$name/seed_$seed/paper_with \
      > $OUT/$name.paper_$seed.log 2>&1 &
  uv run safety-eval "${common[@]}" --output_dir=$OUT/$name/seed_$seed/nominal_with > $OUT/$name.nominal_$seed.log 2>&1
  wait
  for cond in paper_with nominal_with; do
    mkdir -p $dir/$cond; cp $OUT/$name/seed_$seed/$cond/{eval_info.json,tables.md} $dir/$cond/
  done
done
uv run python eval/pooled_table.py $RESULTS --baseline eval/results/octo/release_pause/pause_only > $RESULTS/pooled_table.md
