# cpu-small without the DINO fine-tuning: the random-init ResNet-18 trunk's layer2 features. What
# `safety-demo` trains, in a fraction of cpu-small's time; fine-tuning added 0.006 frame AUROC on
# octo's bank (docs/decisions/0001-detector-recipe.md) at most of the training time
# (docs/decisions/0028-demo-schedule.md).
<<: !include cpu-small.yaml
dino:
  enabled: false
