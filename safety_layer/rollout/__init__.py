"""The safety layer in LeRobot's deployment loop: `safety-rollout` (`python -m safety_layer.rollout`), LeRobot's
rollout context and strategies with a guard between the strategy and the robot
(docs/decisions/0026-rollout-integration.md). Free of any simulator, env, policy or robot name."""
