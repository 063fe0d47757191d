"""The safety layer's overhead per step, side by side with the bare policy in one run.

    uv run python eval/bench_layer_overhead.py --policy_path=CKPT --detector_path=DET --success_model_path=SM \
        [--layer.preset=NAME_OR_PATH] [--layer.detection_stride=N] [--output=FILE.json]

Four copies of the policy see the same observations of nominal bowl episodes: one bare, one inside a
SafetyLayer that scores the frame on a thread of this process concurrently with the policy, one in a
layer that does the same with the detector in its own process (`DetectorProcess`, safety-eval's
default), one in a layer that scores first. Each step times the four calls one after another (same
frame, same machine load), and the env advances with the first layer's action. The bare policy is
only stepped where the layers ran theirs and is reset with them, so a chunked policy (ACT) plans on
the same steps in all four. Reports mean and median times in ms and the mean added time as a ratio to
the bare policy's mean step, the layer's overhead measure. Torch uses one thread per caller.

The layer's config is safety-eval's: the shipped preset for the bowl env and the policy's type unless
`--layer.preset` names another, with `--layer.<field>=VALUE` overrides (docs/decisions/0006-detection-stride.md).
"""

import argparse
import copy
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import yaml
from lerobot_env_bowl.configuration_bowl import BowlEnvConfig
from lerobot_env_bowl.env import BowlEnv
from lerobot_env_bowl.record import PolicyActor

from safety_layer import SafetyLayer, SuccessModel, load_detector
from safety_layer.detector.worker import DetectorProcess
from safety_layer.evaluation.config import split_layer_overrides
from safety_layer.evaluation.preset import resolve_preset

EPISODE_STEPS = BowlEnvConfig().episode_length  # a bare BowlEnv has no TimeLimit


def operating_point(value: str) -> str | float:
    """A stored operating point's name, or a score given as a number."""
    try:
        return float(value)
    except ValueError:
        return value


def main(argv: list[str] | None = None) -> None:
    layer_overrides, argv = split_layer_overrides(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy_path", required=True)
    parser.add_argument("--detector_path", required=True)
    parser.add_argument("--success_model_path", required=True)
    parser.add_argument("--threshold", type=operating_point, default="conformal",
                        help="the detector's stored operating point, or a score")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--target_colour", default=None, help="for single-task policies, e.g. blue")
    parser.add_argument("--policy_override", action="append", default=[], metavar="KEY=VALUE",
                        help="a field of the policy's config, as safety-eval's --policy.KEY=VALUE "
                             "(e.g. n_action_steps=1); repeatable")
    parser.add_argument("--layer.preset", dest="preset", default=None,
                        help="the layer preset, a YAML path or a shipped name (default: the policy's, as "
                             "safety-eval picks it); --layer.<field>=VALUE overrides one of its fields")
    parser.add_argument("--output", type=Path, default=None, help="also write the result to this JSON file")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    overrides = {key: yaml.safe_load(value) for key, value in (o.split("=", 1) for o in args.policy_override)}
    bare = PolicyActor.from_checkpoint(args.policy_path, BowlEnvConfig(target_colour=args.target_colour),
                                       overrides=overrides)
    success_model = SuccessModel.load(args.success_model_path)
    preset = resolve_preset("bowl", args.preset, bare.policy.config.type, layer_overrides)
    layers = {}
    for name, concurrent in (("layer_concurrent", True), ("layer_concurrent_process", True),
                             ("layer_sequential", False)):
        # One detector per layer: a temporal member keeps the history of the frames its layer saw.
        if name == "layer_concurrent_process":
            detector = DetectorProcess(args.detector_path, args.threshold)
        else:
            detector = load_detector(args.detector_path)
            detector.use_threshold(args.threshold)
        layers[name] = SafetyLayer.build(copy.deepcopy(bare.policy), bare.pre, bare.post,
                                         replace(preset, concurrent_detection=concurrent), detector, success_model)
    # The layers decide alike; when theirs resets its policy (ER3, a hand-back), the bare one's queue goes too.
    monitor = layers["layer_concurrent"].monitor
    reset_layer_policy = monitor.on_policy_reset
    monitor.on_policy_reset = lambda: (reset_layer_policy(), bare.reset())
    env = BowlEnv(target_colour=args.target_colour)
    times: dict[str, list[float]] = {"policy": [], **{name: [] for name in layers}}
    scored = {name: [] for name in layers}  # whether each timed step's frame was scored, not only checked
    seed, episode_steps, obs = 0, 0, None

    def new_episode():
        nonlocal obs
        obs, _ = env.reset(seed=seed)
        bare.reset()
        for layer in layers.values():
            layer.reset()

    new_episode()
    while len(times["policy"]) < args.steps:
        batched = bare.lerobot_observation(obs, env.task_description)
        step: dict[str, float] = {}
        with torch.no_grad():
            for name, layer in layers.items():
                start = time.perf_counter()
                layer_action = layer.select_action(batched)
                step[name] = time.perf_counter() - start
                if name == "layer_concurrent":
                    action = layer_action
            # Only steps on which every layer lets the policy act compare like with like.
            compared = all(layer.records[-1].policy_action is not None for layer in layers.values())
            if compared:
                start = time.perf_counter()
                bare.post(bare.policy.select_action(bare.pre(batched)))
                step["policy"] = time.perf_counter() - start
        if compared:
            for name, seconds in step.items():
                times[name].append(seconds)
            for name, layer in layers.items():
                scored[name].append(math.isfinite(layer.records[-1].score))
        obs, _, terminated, truncated, _ = env.step(bare.env_post({"action": action})["action"][0].cpu().numpy())
        episode_steps += 1
        if terminated or truncated or episode_steps >= EPISODE_STEPS:
            seed, episode_steps = seed + 1, 0
            new_episode()
    for layer in layers.values():
        layer.close()
        layer.monitor.detector.close()  # stops a worker process; a no-op for an in-process detector
    env.close()
    # Means are the per-step cost of a policy that plans a chunk every few steps (ACT); medians as well.
    means = {name: 1e3 * float(np.mean(values[5:])) for name, values in times.items()}
    medians = {name: 1e3 * float(np.median(values[5:])) for name, values in times.items()}
    result = {
        "policy": args.policy_path, "policy_overrides": overrides, "detector": args.detector_path,
        "steps": args.steps, "episodes": seed + 1,
        "detection_stride": preset.detection_stride,
        "mean_ms": means, "median_ms": medians,
        # A stride scores fewer frames only while no frame in the debounce window was over the threshold.
        "scored_fraction": {name: float(np.mean(flags[5:])) for name, flags in scored.items()},
        **{"ratio_" + name.removeprefix("layer_"): (means[name] - means["policy"]) / means["policy"] for name in layers},
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(text + "\n")


if __name__ == "__main__":
    main()
