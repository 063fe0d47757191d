"""A detector's threshold, picked from its scores of the held-out splits, and the held-out metrics at it.

Every candidate operating point (conformal per frame, per rollout and at the start, max-F1 on labelled
frames) is computed and stored with the artifact, so a deployment can switch among them without
retraining (docs/decisions/0001-detector-recipe.md).
"""

import math
from dataclasses import dataclass

import numpy as np

from safety_layer.detector.data import FrameSet
from safety_layer.detector.metrics import frame_metrics, per_type_metrics, rollout_metrics
from safety_layer.detector.splits import SplitFrames
from safety_layer.detector.threshold import (
    ThresholdResult,
    conformal_threshold,
    max_f1_threshold,
    rollout_conformal_threshold,
    start_conformal_threshold,
)
from safety_layer.detector.train_config import ThresholdConfig


def choose_threshold(cfg: ThresholdConfig, calibration: FrameSet | None, calibration_scores, fit: FrameSet | None,
                     fit_scores) -> tuple[ThresholdResult, dict[str, ThresholdResult]]:
    """Returns (chosen, all computed candidates by method)."""
    candidates: dict[str, ThresholdResult] = {}
    if calibration_scores is not None:
        candidates["conformal"] = conformal_threshold(calibration_scores, cfg.false_alarm_rate)
        rate = cfg.rollout_false_alarm_rate
        if rate is not None and len(calibration.episodes) >= math.ceil(1 / rate) - 1:
            candidates["conformal_rollout"] = rollout_conformal_threshold(
                calibration_scores, calibration.episode_index, rate, cfg.debounce_n, cfg.debounce_m)
        rate = cfg.start_false_alarm_rate
        if rate is not None and len(calibration.episodes) >= math.ceil(1 / rate) - 1:
            candidates["start"] = start_conformal_threshold(
                calibration_scores, calibration.episode_index, calibration.frame_index, rate)
    if fit is not None and fit.anomaly.any():
        candidates["max_f1"] = max_f1_threshold(fit.anomaly, fit_scores)
    method = cfg.method
    if method == "auto":
        method = "max_f1" if "max_f1" in candidates else "conformal"
    if method not in candidates:
        raise ValueError(f"threshold method {method!r} is not available: it needs "
                         f"{'labelled anomalous validation frames' if method == 'max_f1' else 'calibration frames'}")
    return candidates[method], candidates


@dataclass
class Calibration:
    """A chosen operating point with every candidate (`threshold_info`, stored with the artifact), the
    held-out metrics at it, and the float64 scores of each split they were computed from."""

    threshold: float
    threshold_info: dict
    metrics: dict
    scores: dict[str, np.ndarray | None]


def calibrate(scores: dict, cfg: ThresholdConfig, frames: SplitFrames) -> Calibration:
    """Picks the threshold from the splits' scores ({"calibration", "val_fit", "val_test"}: array or None)
    and computes the held-out metrics."""
    calibration, val_fit, val_test = frames.calibration, frames.val_fit, frames.val_test
    # In float64, as the layer compares: against float32 scores a threshold just above one of them would
    # round back onto it, and the metrics would count as alarms frames the layer lets pass.
    scores = {k: None if v is None else np.asarray(v, dtype=np.float64) for k, v in scores.items()}
    chosen, candidates = choose_threshold(cfg, calibration, scores["calibration"], val_fit, scores["val_fit"])
    n, m = cfg.debounce_n, cfg.debounce_m
    threshold_info = {"method": chosen.method, "params": chosen.params, "stats": chosen.stats,
                      "candidates": {k: v.to_dict() for k, v in candidates.items()}}
    result = {"threshold": chosen.to_dict(), "candidates": {k: v.to_dict() for k, v in candidates.items()}}
    # `start` judges first frames only (the layer's start check), so it is reported on first frames.
    frame_candidates = {k: v for k, v in candidates.items() if k != "start"}
    if "start" in candidates:
        result["start_check"] = start_check_metrics(candidates["start"].value, calibration, scores["calibration"],
                                                    val_test, scores["val_test"])
    if val_test is not None:
        # Every candidate's operating point on the same held-out frames, so the choice can be judged.
        result["test_by_candidate"] = {
            name: {"threshold": cand.value,
                   "frames": frame_metrics(val_test.anomaly, scores["val_test"], cand.value),
                   "rollouts": rollout_metrics(val_test.episode_index, val_test.anomaly, scores["val_test"],
                                               cand.value, n, m),
                   "nominal_rollouts": None if calibration is None else rollout_metrics(
                       calibration.episode_index, None, scores["calibration"], cand.value, n, m)}
            for name, cand in frame_candidates.items()
        }
        result["test_frames"] = frame_metrics(val_test.anomaly, scores["val_test"], chosen.value)
        result["test_by_type"] = per_type_metrics(val_test.anomaly, val_test.anomaly_type, scores["val_test"],
                                                  chosen.value, val_test.type_name)
        result["test_rollouts"] = rollout_metrics(val_test.episode_index, val_test.anomaly, scores["val_test"],
                                                  chosen.value, n, m)
    if calibration is not None:
        result["calibration_frames"] = {
            "n_frames": int(len(calibration)),
            "false_alarm_rate": float((scores["calibration"] >= chosen.value).mean()),
        }
        result["calibration_rollouts"] = rollout_metrics(
            calibration.episode_index, None, scores["calibration"], chosen.value, n, m)
    return Calibration(chosen.value, threshold_info, result, scores)


def start_check_metrics(threshold: float, calibration: FrameSet, calibration_scores, val_test: FrameSet | None,
                        test_scores) -> dict:
    """The start check on episodes' first frames: its false-alarm rate on the calibration episodes and,
    with a labelled test set, precision / recall on the test episodes' first frames."""
    first = calibration.frame_index == 0
    out = {"threshold": threshold, "calibration_episodes": int(first.sum()),
           "calibration_false_alarm_rate": float((calibration_scores[first] >= threshold).mean())}
    if val_test is not None:
        first = val_test.frame_index == 0
        out["test_first_frames"] = frame_metrics(val_test.anomaly[first], test_scores[first], threshold)
    return out
