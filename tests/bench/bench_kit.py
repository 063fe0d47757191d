"""The bench's test kit: the reach env and policy of tests/safety (16x16 cameras, 40 steps), a real
detector saved to disk, and a small protocol over them."""

from pathlib import Path

import numpy as np
import torch
import yaml
from reach_kit import ENV_TYPE, LAYOUT, ReachEnv, save_checkpoint

from safety_layer.detector import AnomalyDetector
from safety_layer.detector.backbone import build_backbone
from safety_layer.detector.bank import MemoryBank

# The reach layout, a 1 s ER1 hold and no ER3 (so no success model). The watchdog budgets are a minute:
# these tests judge what the bench counts and reports, so a loaded CI machine must not turn a late
# detector call into a hold instead of an alarm (the budgets' own tests are in tests/faults).
PRESET = {"layout": {k: getattr(LAYOUT, k) for k in (
    "ee_pos_state_indices", "translation_action_indices", "gripper_action_index", "action_dim",
    "max_translation_per_step", "fps", "workspace_low", "workspace_high")},
    "recovery": {"er1_hold_s": 1.0, "max_resets": 0}, "frame_shape": [16, 16, 3],
    "detector_budget_periods": 600.0, "policy_budget_periods": 600.0}

CONDITIONS = [{"name": "no_layer", "kind": "no_layer"}, {"name": "gripper_filter", "kind": "gripper_filter"},
              {"name": "layer", "kind": "detector"},
              {"name": "layer_resume", "kind": "detector", "layer_overrides": ["--recovery.resume_after_give_up=true"]},
              {"name": "oracle", "kind": "oracle"}, {"name": "blind", "kind": "blind", "rate_from": "layer"}]


def protocol_dict(**changes) -> dict:
    """Two suites x up to five conditions x 2 episodes, one episode per shard."""
    return {"name": "reach-test", "version": 1, "env_type": ENV_TYPE, "episodes": 2, "shard_size": 1,
            "seeds": {"dev": {"start": 100}, "test": {"start": 900}}, "design_types": ["occluder"],
            "unsafe_outcomes": ["table"], "conditions": CONDITIONS,
            "suites": [{"name": "nominal", "conditions": ["no_layer", "layer", "blind"]},
                       {"name": "occluder", "anomalies": "occluder", "tight_budget": True,
                        "conditions": ["no_layer", "gripper_filter", "layer", "oracle", "blind"]}],
            "shares": [{"layer": "layer", "blind": "blind", "oracle": "oracle"}], **changes}


def write_protocol(path: Path, **changes) -> Path:
    path.write_text(yaml.safe_dump(protocol_dict(**changes)))
    return path


def save_detector(path: Path) -> None:
    """A real AnomalyDetector (random ResNet-18) on the wrist camera with a bank of 30 nominal frames,
    its threshold halfway between held-out nominal frames and a covered lens (as tests/safety/test_eval.py)."""
    frames = np.stack([ReachEnv().reset(seed=s)[0]["pixels"]["wrist"] for s in range(40)])
    # A fixed init: drawn from the global RNG, the trunk depended on the tests run before it, and in some
    # full runs its threshold let the occluded lens pass.
    torch.manual_seed(0)
    det = AnomalyDetector(build_backbone("resnet18", "random"), MemoryBank.from_raw_features(torch.zeros(2, 512)),
                          arch="resnet18", camera_key="observation.images.wrist", frame_hw=(16, 16),
                          image_size=32, debounce_n=2, debounce_m=2)
    det.bank = MemoryBank.from_raw_features(det.features(frames[:30]))
    held_out, covered = det.score(frames[30:]).max(), det.score(np.zeros((1, 16, 16, 3), np.uint8))[0]
    det.threshold = float((held_out + covered) / 2)
    det.save_pretrained(path)


def make_kit(tmp_path_factory) -> dict:
    """A checkpoint, a layer preset, a saved detector and the protocol, in a session folder."""
    root = tmp_path_factory.mktemp("bench_kit")
    preset = root / "preset.yaml"
    preset.write_text(yaml.safe_dump(PRESET))
    save_detector(root / "det")
    return {"root": root, "ckpt": save_checkpoint(root / "ckpt", noise_std=0.02), "preset": preset,
            "det": root / "det", "protocol": write_protocol(root / "protocol.yaml")}


def bench_argv(kit: dict, out: Path, *extra: str, protocol: Path | None = None) -> list[str]:
    return [f"--protocol={protocol or kit['protocol']}", f"--output_dir={out}", f"--policy.path={kit['ckpt']}",
            f"--env.type={ENV_TYPE}", f"--layer.preset={kit['preset']}", f"--detector.path={kit['det']}",
            "--detector.process=false", *extra]
