# Safety-layer preset for LeRobot's ACT on the bowl scene (configs/policy/act-cpu-small.yaml): safety-eval
# picks configs/safety/<env.type>_<policy.type>.yaml over configs/safety/<env.type>.yaml. Everything is
# bowl.yaml's except what is set below.
<<: !include bowl.yaml
# Score the frame each action chunk is planned on while nothing is amiss (every frame once one is over
# threshold): ACT plans n_action_steps = 10 actions at a time and pops its queue in between (~1 ms), so
# scoring every frame cost 3.2x its step, and the stride, counted in the policy's steps, lines the scored
# frames up with the planning ones, where the detector runs alongside the policy (README, "Overhead").
detection_stride: 10
