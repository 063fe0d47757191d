# One fresh seed set for octo: nominal and `paper` without the layer, and both with it at ER1 pauses of
# 4.5 s (configs/safety/bowl.yaml) and 2.5 s (eval/results/octo/er1_hold_2.5s/bowl_er1_hold_2.5s.yaml).
#   bash eval/results/octo/er1_hold_fresh_seeds/run_fresh_seed.sh 600000   (then 700000)
set -euo pipefail
export UV_PYTHON_DOWNLOADS=never MUJOCO_GL=egl HF_HUB_OFFLINE=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
seed=$1; OUT=outputs/er1_hold_fresh/seed_$seed
CKPT=outputs/train/octo-cpu-small/checkpoints/last/pretrained_model
common=(--policy.path=$CKPT --env.type=bowl --eval.n_episodes=50 --seed=$seed --rerun=false)
layer=(--safety=true --detector.path=outputs/detector_octo --detector.threshold=conformal
       --success_model.path=outputs/safety_eval_octo/success_model --hand_back_from_start=true)
uv run safety-eval "${common[@]}" --safety=false --output_dir=$OUT/nominal
uv run safety-eval "${common[@]}" --safety=false --anomalies=paper --output_dir=$OUT/paper_without
for hold in 4.5 2.5; do
  preset=(); [[ $hold == 2.5 ]] && preset=(--safety_preset=eval/results/octo/er1_hold_2.5s/bowl_er1_hold_2.5s.yaml)
  uv run safety-eval "${common[@]}" "${layer[@]}" "${preset[@]}" --anomalies=paper --output_dir=$OUT/paper_with_hold$hold
  uv run safety-eval "${common[@]}" "${layer[@]}" "${preset[@]}" --output_dir=$OUT/nominal_with_hold$hold
done
