"""Fitting a sharpness member (`SharpnessDetector`) on a trained frame member's camera: its statistics
from the bank episodes, its threshold at its own false-alarm rate on the same held-out episodes
(docs/decisions/0002-detector-members.md)."""

import time
from dataclasses import replace

from safety_layer.detector.calibration import calibrate
from safety_layer.detector.report import TrainingReport
from safety_layer.detector.sharpness import SharpnessDetector
from safety_layer.detector.splits import SplitFrames
from safety_layer.detector.train_config import TrainDetectorConfig
from safety_layer.detector.train_frame import TrainedMember


def train_sharpness_member(cfg: TrainDetectorConfig, camera: TrainedMember, frames: SplitFrames) -> TrainedMember:
    """A sharpness member on the camera of the trained frame member `camera`, fit on its split `frames`."""
    t_start = time.perf_counter()
    base = camera.detector
    det = SharpnessDetector.fit(frames.bank.frames, camera_key=base.camera_key, frame_hw=base.frame_hw, roi=base.roi,
                                debounce_n=cfg.threshold.debounce_n, debounce_m=cfg.threshold.debounce_m)
    scores = {split: None if split_frames is None or len(split_frames) == 0 else det.score(split_frames.frames)
              for split, split_frames in frames.scored().items()}
    evaluation = calibrate(scores, replace(cfg.threshold, false_alarm_rate=cfg.sharpness.false_alarm_rate), frames)
    det.threshold, det.threshold_info = evaluation.threshold, evaluation.threshold_info
    # Nothing to fine-tune: compared without fine-tuning, it is the same member either way.
    compared = camera.report.without_finetuning is not None
    timings = {"total_train_s": time.perf_counter() - t_start, "bank_frames": len(frames.bank)}
    source = camera.report
    report = TrainingReport(
        splits=source.splits, test_source=source.test_source, camera_key=source.camera_key,
        frame_hw=source.frame_hw, roi=source.roi, metrics=evaluation.metrics, scores=evaluation.scores,
        timings=timings, score_unit="largest shortfall of log detail energy below the nominal mean, in nominal stds",
        without_finetuning=evaluation.metrics if compared else None,
        without_finetuning_scores=evaluation.scores if compared else None)
    det.extra = {"metrics": evaluation.metrics, "timings": timings}
    return TrainedMember(det, report)
