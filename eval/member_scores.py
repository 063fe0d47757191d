"""Shared by the eval scripts that rescore a multi-member detector's members: the detector with its
held-out nominal calibration episodes (named in its report), and labelled datasets, all scored through
the same `score_views` the safety layer calls, each member separately."""

import argparse
import json
from pathlib import Path

import numpy as np

from safety_layer import load_detector
from safety_layer.detector.data import FrameSet, load_frames
from safety_layer.detector.multi import MultiCameraDetector, score_episodes


def rescoring_parser(doc: str, *, val: bool) -> argparse.ArgumentParser:
    """The arguments every rescoring script takes: the detector, the rollouts it was trained with, the
    labelled test set (and, with `val`, the validation set), its false-alarm rate and the output file."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--detector_path", type=Path, required=True)
    parser.add_argument("--rollouts_root", type=Path, required=True,
                        help="the rollouts the detector was trained with (its --rollouts.root), which hold its "
                             "calibration episodes")
    if val:
        parser.add_argument("--val_root", type=Path, default=Path("datasets/bowl_expert_paper_val"))
    parser.add_argument("--test_root", type=Path, default=Path("datasets/bowl_expert_paper_test"))
    parser.add_argument("--false_alarm_rate", type=float, default=0.01)
    parser.add_argument("--output", type=Path, default=None)
    return parser


def detector_and_calibration(detector_path: Path, rollouts_root: Path, purpose: str
                             ) -> tuple[MultiCameraDetector, dict[str, np.ndarray], np.ndarray]:
    """The multi-member detector, each member's scores of its calibration episodes and their episode
    index. Members are scored as score / normalizer whatever the detector's own combination, so every
    rule starts from the same numbers (a rank among calibration scores is the same in either unit)."""
    det = load_detector(detector_path)
    if not isinstance(det, MultiCameraDetector):
        raise SystemExit(f"{detector_path} holds a single detector: there is {purpose}")
    det.combination = "max_ratio"
    episodes = json.loads((detector_path / "report.json").read_text())["splits"]["calibration_episodes"]
    frames = {k: load_frames("local/calibration", rollouts_root, k, episodes=episodes, progress=False)
              for k in det.camera_keys}
    return det, score_episodes(det, frames), next(iter(frames.values())).episode_index


def labelled_scores(det: MultiCameraDetector, root: Path) -> tuple[dict[str, np.ndarray], FrameSet]:
    """Each member's scores of a labelled dataset, and its frames (for the labels)."""
    frames = {k: load_frames("local/labelled", root, k, progress=False) for k in det.camera_keys}
    return score_episodes(det, frames), next(iter(frames.values()))
