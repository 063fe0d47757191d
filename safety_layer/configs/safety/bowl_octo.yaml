# Safety-layer preset for octo on the bowl scene: safety-eval picks the shipped <env.type>_<policy.type>.yaml
# over <env.type>.yaml. Everything is bowl.yaml's except what is set below.
<<: !include bowl.yaml
# Score every second frame while nothing is amiss (every frame once one is over threshold). Octo's step
# (17-28 ms) is about what the four-member detector costs a frame, so at every frame the layer added
# 0.22-0.56 of the step on this 2-core machine; at 2, 0.09-0.16 in four runs, with 126 of 150 `paper`
# episodes succeeding against 125 at every frame (docs/decisions/0006-detection-stride.md).
detection_stride: 2
