# One untouched seed set for octo: nominal and `paper` without the layer, and both with it, under the
# previous settings (ER1 4.5 s, no release pause) and octo's settings of this version (ER1 2.5 s, the
# preset's 0.2 s release pause).
#   bash eval/results/octo/release_pause/run_fresh_seed.sh 800000   (and 900000)
set -euo pipefail
export UV_PYTHON_DOWNLOADS=never MUJOCO_GL=egl HF_HUB_OFFLINE=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
seed=$1; OUT=outputs/release_pause_fresh/seed_$seed
CKPT=outputs/train/octo-cpu-small/checkpoints/last/pretrained_model
common=(--policy.path=$CKPT --env.type=bowl --eval.n_episodes=50 --seed=$seed --rerun=false)
layer=(--safety=true --detector.path=outputs/detector_octo --detector.threshold=conformal
       --success_model.path=outputs/safety_eval_octo/success_model --hand_back_from_start=true)
uv run safety-eval "${common[@]}" --safety=false --output_dir=$OUT/nominal
uv run safety-eval "${common[@]}" --safety=false --anomalies=paper --output_dir=$OUT/paper_without
for settings in previous this_version; do
  flags=(--release_pause_s=0); [[ $settings == this_version ]] && flags=(--er1_hold_s=2.5)
  uv run safety-eval "${common[@]}" "${layer[@]}" "${flags[@]}" --anomalies=paper --output_dir=$OUT/paper_with_$settings
  uv run safety-eval "${common[@]}" "${layer[@]}" "${flags[@]}" --output_dir=$OUT/nominal_with_$settings
done
