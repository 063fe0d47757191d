"""The layer's cost per control tick inside LeRobot's rollout loop (target: <= 5 ms at 30 fps beside the
policy's inference; no tick late by a period because of it)."""

import json

import numpy as np
import pytest
import torch
from artifacts_kit import build_artifacts
from overhead_kit import measure, rollout_args
from policy_kit import save_tiny_act
from rollout_kit import IMAGE_SIZE, ScriptedScorer

from safety_layer.detector import load_detector

torch.set_num_threads(1)  # the policy and the detector share the machine's cores with the loop


def test_the_guards_own_work_stays_within_budget_beside_a_policy(tmp_path):
    """With a scorer that costs nothing, what remains is the guard's own per-tick work (conversion, the
    judging thread's hand-off, the monitor's decision, the envelope): it must fit the 5 ms target. The
    median, as a shared machine's scheduler stalls any thread now and then."""
    policy = save_tiny_act(tmp_path / "policy", IMAGE_SIZE, np.array([0.14, -0.51, -0.16, -2.61, -0.09, 0.54, 0.28, 0.1]))
    result = measure(rollout_args(policy), ScriptedScorer(), ticks=40, guarded=True)
    print(json.dumps(result))
    assert result["outcomes"].get("POLICY_ACTION") == 40  # every tick judged and driven by the policy
    assert result["guard_ms_median"] <= 5.0 and result["ratio_same_ticks"] < 1.25
    assert result["late_by_guard"] == 0


@pytest.mark.slow
@pytest.mark.parametrize(("stride", "feature_layer"), [(1, "layer4"), (5, "layer4"), (1, "layer2")])
def test_overhead_with_a_real_detector(tmp_path, stride, feature_layer):
    """Prints ms per tick with and without the layer (a random-init ResNet-18 detector at 32 px, in
    process, its features from the last stage or from layer2 as cpu-small's; ACT's chunk is 5 steps, so
    stride 5 scores the frames it plans on)."""
    policy, detector_dir = build_artifacts(tmp_path, feature_layer=feature_layer)
    args = [*rollout_args(policy), f"--layer.detection_stride={stride}"]
    without = measure(args, None, ticks=90, guarded=False)
    with_layer = measure(args, load_detector(detector_dir), ticks=90, guarded=True)
    print(json.dumps({"stride": stride, "feature_layer": feature_layer, "without": without, "with": with_layer,
                      "ratio_ab": with_layer["tick_ms"] / without["tick_ms"]}))
    assert with_layer["outcomes"].get("POLICY_ACTION", 0) > 0
