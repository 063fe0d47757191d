# The paper's detector (Sec. III-B, Alg. 1; its code's DINO settings, with a warm-up that actually warms
# up): ResNet-50 (2048-d) from ImageNet weights, 224 px, 2 global + 6 local crops, 65536-d DINO head,
# 100 epochs, batch 64. Needs a GPU, and the ImageNet weights in the torch hub cache: offline, pass
# --backbone.init=file --backbone.weights_path=resnet50.safetensors.
camera_key: observation.images.wrist
device: auto
backbone:
  arch: resnet50
  init: imagenet
  image_size: 224
dino:
  enabled: true
  epochs: 100
  batch_size: 64
  lr: 0.001
  weight_decay: 0.0
  n_local_views: 6
  head_hidden_dim: 2048
  bottleneck_dim: 256
  output_dim: 65536
  warmup_teacher_temp: 0.04
  teacher_temp: 0.07
  warmup_teacher_temp_epochs: 10
  num_workers: 8
bank:
  index: flat
  k: 1
threshold:
  method: max_f1
  false_alarm_rate: 0.01
  debounce_n: 2
  debounce_m: 2
