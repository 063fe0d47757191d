"""safety-eval as a library: the rollout loop, metrics, statistics and tables behind `safety_layer.cli.eval`."""
