# CPU default (2 cores): resnet18 from random init (ImageNet weights cannot be downloaded offline),
# DINO fine-tuned on the nominal frames at the cameras' 128 px. The bank holds pooled layer2 features:
# on the bowl paper suite they separate anomalies better than the final stage (frame AUROC 0.77 vs
# 0.64 in a side-by-side probe), and scoring stops after layer2, about half the network.
camera_key: observation.images.wrist
# The bowl scene's fixed camera sees the arm and the background in its upper half and the table in its
# lower half. Judging the lower half only raised that camera's frame AUROC on the paper suite from 0.70
# to 0.77 (bowl upside down 0.58 -> 0.79) in a side-by-side probe. Used when that camera is trained.
camera_rois:
  observation.images.scene: [0.5, 0.0, 1.0, 1.0]
# The wrist camera's fast close-up descents are sampled sparsely in the bank, and octo's nominal ones
# there scored 1.3-1.5x the threshold, raising false alarms that repeated until the budget ran out.
# Scaling the wrist member's distance by the bank's spacing (MemoryBank) took octo's nominal success
# with the layer from 89 % to 91 % and under the paper suite from 77 % to 79 %
# (docs/decisions/0014-sparse-scaling-wrist.md). Not for the scene camera: its held-out AUROC fell from
# 0.81 to 0.59 in a probe.
sparse_scaling_cameras: [observation.images.wrist]
# Several members (--camera_keys) are judged together in `rank_ratio` units: below a member's 1 % nominal
# quantile its score is ranked among its calibration scores, from there on divided by that quantile. Every
# decision at a threshold >= 1 (the conformal ones the layer uses) is `max_ratio`'s; ranking the nominal
# bulk raised octo's recommended detector's held-out frame AUROC from 0.944 to 0.961
# (docs/decisions/0004-rank-ratio-combination.md).
# Needs a calibration split (threshold.calibration_fraction > 0).
combination: rank_ratio
device: auto
# One thread: on a shared 2-core machine a second thread oversubscribes the cores (2.7x slower DINO steps).
num_threads: 1
# The camera members train side by side, one process per core: cpu-small-bowl's 200 expert episodes took
# 812 s instead of 1372 s, the same artifacts byte for byte (docs/decisions/0031-camera-workers.md).
camera_workers: 2
# The same trunk without fine-tuning, scored on every split beside it (a second bank pass and evaluation
# per member), took cpu-small-bowl from 647 s to 812 s and trains nothing the detector keeps;
# --compare_without_finetuning=true measures what DINO buys
# (docs/decisions/0032-dino-head-and-comparison-pass.md).
compare_without_finetuning: false
backbone:
  arch: resnet18
  init: random
  image_size: 128
  feature_layer: layer2
dino:
  enabled: true
  epochs: 3
  batch_size: 32
  lr: 0.001
  n_local_views: 2
  head_hidden_dim: 512
  bottleneck_dim: 64
  output_dim: 2048
  warmup_teacher_temp: 0.04
  teacher_temp: 0.07
  warmup_teacher_temp_epochs: 3
  # 75 DINO steps at 128 px: about 6.8 min per camera member, side by side on an idle 2-core machine.
  max_frames: 800
bank:
  index: exact
  k: 1
  # Every frame: the expert episodes are short (~26 frames), so the bank is small (~4k frames).
  frame_stride: 1
threshold:
  method: auto
  false_alarm_rate: 0.01
  calibration_fraction: 0.2
  val_fit_fraction: 0.5
  debounce_n: 2
  debounce_m: 3
