"""How well and at what cost a detector's anomaly maps localise, on a recorded dataset with masks.

    uv run python eval/anomaly_maps.py --detector outputs/detector --dataset datasets/bowl_masks_test \
        [--repo-id local/bowl_masks_test] [--out FILE.json] [--repeats 50]

Pixel-level AUROC of the maps against the anomaly masks `bowl-record --anomalies=...` stores (per type,
per camera and pooled; `safety_layer.detector.localization`), and the cost side by side on the same
frames, one torch thread: the layer's `score_views` per step with the patch banks loaded and with them
removed (the artifact as it was before anomaly maps), and one `anomaly_maps` call, which the layer's
recording makes on alarmed frames only (docs/decisions/0027-anomaly-maps.md).
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from safety_layer.detector import load_detector
from safety_layer.detector.data import load_frames
from safety_layer.detector.detector import AnomalyDetector
from safety_layer.detector.localization import load_masks, localization_report
from safety_layer.detector.multi import MultiCameraDetector
from safety_layer.detector.scorer import AnomalyScorer


def _members(detector: AnomalyScorer) -> list:
    return list(detector.members.values()) if isinstance(detector, MultiCameraDetector) else [detector]


def _ms_per_call(fn, repeats: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    return 1000 * (time.perf_counter() - t0) / repeats


def cost(detector: AnomalyScorer, views: list[dict], repeats: int) -> dict:
    """ms per step of `score_views` with and without the patch banks, interleaved round by round so both
    see the same machine load, and ms per `anomaly_maps` call on the same views."""
    banks = {id(m): m.patch_bank for m in _members(detector) if isinstance(m, AnomalyDetector) and m.patch_bank is not None}

    def score_all():
        for v in views:
            detector.reset()
            detector.score_views(v)

    with_banks, without = [], []
    for _ in range(repeats):
        with_banks.append(_ms_per_call(score_all, 1) / len(views))
        for m in _members(detector):
            if id(m) in banks:
                m.patch_bank = None
        without.append(_ms_per_call(score_all, 1) / len(views))
        for m in _members(detector):
            if id(m) in banks:
                m.patch_bank = banks[id(m)]
    cameras = {k: views[0][k] for k in detector.camera_keys}
    return {"score_ms_per_step_with_patch_banks": float(np.median(with_banks)),
            "score_ms_per_step_without_patch_banks": float(np.median(without)),
            "anomaly_maps_ms_per_call": _ms_per_call(lambda: detector.anomaly_maps(cameras), repeats),
            "cameras_mapped": sorted(detector.anomaly_maps(cameras))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detector", required=True, help="a trained detector directory (safety-train-detector)")
    parser.add_argument("--dataset", required=True, help="a LeRobotDataset recorded with anomaly masks")
    parser.add_argument("--repo-id", default=None, help="its repo id (default: local/<directory name>)")
    parser.add_argument("--repeats", type=int, default=50, help="timing repeats (0: no timing)")
    parser.add_argument("--out", type=Path, default=None, help="also write the result as JSON here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    repo_id = args.repo_id or f"local/{Path(args.dataset).name}"
    detector = load_detector(args.detector)
    keys = list(detector.camera_keys)
    frames = {k: load_frames(repo_id, args.dataset, k, progress=False, state_key="observation.state") for k in keys}
    result = {"detector": str(args.detector), "dataset": str(args.dataset),
              "pixel_auroc": localization_report(detector, frames, {k: load_masks(repo_id, args.dataset, k) for k in keys})}
    if args.repeats:
        first = next(iter(frames.values()))
        rows = np.linspace(0, len(first) - 1, 20).round().astype(int)
        views = [{**{k: f.frames[[r]] for k, f in frames.items()},
                  **{s: first.states[[r]] for s in detector.state_keys}} for r in rows]
        result["cost"] = {"torch_threads": 1, **cost(detector, views, args.repeats)}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
