"""Judging trained members together (`MultiCameraDetector`): each member's unit, the combined score of
the held-out splits, and the combined threshold calibrated on it (docs/decisions/0004-rank-ratio-combination.md)."""

import numpy as np

from safety_layer.detector.calibration import calibrate
from safety_layer.detector.multi import (
    COMBINATIONS,
    MultiCameraDetector,
    combined_score,
    member_dirname,
    member_units,
)
from safety_layer.detector.report import TrainingReport
from safety_layer.detector.splits import SplitFrames
from safety_layer.detector.train_config import TrainDetectorConfig
from safety_layer.detector.train_frame import TrainedMember, views_per_second


def _normalizer(metrics: dict, fallback: float) -> float:
    """A member's unit of score: its per-frame conformal threshold (a high nominal quantile)."""
    conformal = metrics["candidates"].get("conformal")
    return float(conformal["value"]) if conformal is not None else float(fallback)


def _combine_scores(member_scores: dict[str, dict], combination: str, normalizers: dict[str, float]) -> dict:
    """Every split's combined scores from the members' ({member: {split: scores}}); a ranked combination
    ranks each member's among its own calibration scores of the same kind."""
    splits = next(iter(member_scores.values()))
    calibration = {name: scores["calibration"] for name, scores in member_scores.items()}
    return {split: None if splits[split] is None else combined_score(member_units(
                {name: scores[split] for name, scores in member_scores.items()}, combination, normalizers, calibration)
            ).astype(np.float32) for split in splits}


def train_ensemble(cfg: TrainDetectorConfig, members: dict[str, TrainedMember],
                   frames: dict[str, SplitFrames]) -> tuple[MultiCameraDetector, TrainingReport]:
    """The multi-camera detector of the trained `members` (by member name), calibrated on the combined
    scores of the held-out splits that every camera's `frames` share."""
    first = next(iter(members.values())).report
    shared = next(iter(frames.values()))
    reports = {name: member.report for name, member in members.items()}
    normalizers = {name: _normalizer(r.metrics, members[name].detector.threshold) for name, r in reports.items()}
    det = MultiCameraDetector(
        {name: member.detector for name, member in members.items()}, normalizers, debounce_n=cfg.threshold.debounce_n,
        debounce_m=cfg.threshold.debounce_m, combination=cfg.combination,
        calibration_scores=None if shared.calibration is None else {
            name: r.scores["calibration"] for name, r in reports.items()})
    scores = _combine_scores({name: r.scores for name, r in reports.items()}, cfg.combination, normalizers)
    evaluation = calibrate(scores, cfg.threshold, shared)
    det.threshold, det.threshold_info = evaluation.threshold, evaluation.threshold_info
    without = None
    if all(r.without_finetuning is not None for r in reports.values()):
        baseline_units = {name: _normalizer(r.without_finetuning, r.without_finetuning["threshold"]["value"])
                          for name, r in reports.items()}
        baseline_scores = _combine_scores({name: r.without_finetuning_scores for name, r in reports.items()},
                                          cfg.combination, baseline_units)
        without = calibrate(baseline_scores, cfg.threshold, shared).metrics
    timed = {camera: split.val_test if split.val_test is not None else split.calibration
             for camera, split in frames.items()}
    views = {camera: split_frames.frames[:1] for camera, split_frames in timed.items()}
    views.update({key: next(iter(timed.values())).states[:1] for key in det.state_keys})
    timings = {f"{member_dirname(name)}_train_s": r.timings["total_train_s"] for name, r in reports.items()}
    timings["total_train_s"] = sum(timings.values())
    timings["single_frame_fps"] = views_per_second(det, views)
    report = TrainingReport(
        splits=first.splits, test_source=first.test_source, camera_key=" + ".join(members), frame_hw=first.frame_hw,
        metrics=evaluation.metrics, scores=scores, timings=timings, members={name: member_dirname(name) for name in members}, normalizers=normalizers,
        combination=cfg.combination, score_unit=f"combined score ({COMBINATIONS[cfg.combination]})",
        without_finetuning=without)
    det.extra = {"metrics": evaluation.metrics, "timings": timings}
    return det, report
