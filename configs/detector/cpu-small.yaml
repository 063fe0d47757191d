# CPU default (2 cores): resnet18 from random init (ImageNet weights cannot be downloaded offline),
# DINO fine-tuned on the nominal frames. The 128 px camera frames are resized to 96 px: about half the
# cost of 128 px, for >= 30 frames/s single-frame scoring and <= 20 min training on the bowl datasets.
camera_key: observation.images.wrist
device: auto
# One thread: on a shared 2-core machine a second thread oversubscribes the cores (2.7x slower DINO steps).
num_threads: 1
backbone:
  arch: resnet18
  init: random
  image_size: 96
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
  # ~110 DINO steps: about 12 min at ~6.5 s/step on the shared 2-core machine.
  max_frames: 1200
bank:
  index: exact
  k: 1
  # Frames 0.1 s apart are near-duplicates; every 2nd halves extraction and search cost.
  frame_stride: 2
threshold:
  method: auto
  false_alarm_rate: 0.01
  calibration_fraction: 0.2
  val_fit_fraction: 0.5
  debounce_n: 2
  debounce_m: 3
