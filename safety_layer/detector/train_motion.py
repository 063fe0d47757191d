"""Training a temporal member (`MotionDetector`) on a trained frame member's camera: the same trunk,
region of interest and episode splits, a bank of the bank episodes' lagged differences
(docs/decisions/0002-detector-members.md)."""

import copy
import time

import numpy as np
import torch

from safety_layer.detector.bank import MemoryBank
from safety_layer.detector.calibration import calibrate
from safety_layer.detector.data import FrameSet
from safety_layer.detector.motion import MotionDetector, lagged_differences, lagged_states
from safety_layer.detector.report import TrainingReport
from safety_layer.detector.splits import SplitFrames
from safety_layer.detector.train_config import MotionConfig, TrainDetectorConfig
from safety_layer.detector.train_frame import TrainedMember, extract, make_bank


def _states(frames: FrameSet, motion: MotionConfig, split: str) -> np.ndarray | None:
    """The robot states at both ends of each lagged difference, when the member is state-conditioned."""
    if motion.state_key is None:
        return None
    if frames.states is None:
        raise ValueError(f"--motion.state_key={motion.state_key}: the {split} frames' dataset has no "
                         f"{motion.state_key!r} column to condition on")
    return lagged_states(frames.states, frames.episode_index, frames.frame_index, motion.lag, motion.state_indices)


def _differences(frames: FrameSet | None, lag: int) -> np.ndarray | None:
    if frames is None or len(frames) == 0:
        return None
    return lagged_differences(frames.frames, frames.episode_index, frame_index=frames.frame_index, lag=lag)


def train_motion_member(cfg: TrainDetectorConfig, camera: TrainedMember, frames: SplitFrames) -> TrainedMember:
    """A temporal member on the trained frame member `camera` and its camera's split `frames`: its bank
    holds the lagged differences of the bank episodes; it is calibrated and evaluated on the same held-out
    episodes (and, when `camera` was compared without fine-tuning, so is it)."""
    t_start = time.perf_counter()
    motion, lag, base = cfg.motion, cfg.motion.lag, camera.detector
    sets = {"bank": frames.bank, **frames.scored()}
    differences = {split: _differences(split_frames, lag) for split, split_frames in sets.items()}
    states = {split: None if split_frames is None or len(split_frames) == 0 else _states(split_frames, motion, split)
              for split, split_frames in sets.items()}
    n_state = 0 if motion.state_key is None else 2 * len(motion.state_indices)
    # Image dimensions keep their z-scored unit; the state's are scaled by its weight.
    weights = None if motion.state_key is None else torch.cat(
        [torch.ones(base.feature_dim), torch.full((n_state,), float(motion.state_weight))])

    def build_and_evaluate(backbone):
        det = MotionDetector(
            copy.deepcopy(backbone), MemoryBank.from_raw_features(torch.zeros(2, base.feature_dim + n_state)),
            lag=lag, state_key=motion.state_key, state_indices=motion.state_indices or None,
            arch=base.arch, camera_key=base.camera_key, frame_hw=base.frame_hw, image_size=base.image_size,
            debounce_n=cfg.threshold.debounce_n, debounce_m=cfg.threshold.debounce_m, batch_size=cfg.batch_size,
            device=base.device, roi=base.roi)

        def raw(split: str) -> torch.Tensor:
            features = extract(det, differences[split], cfg.progress, f"motion {split} features")
            return features if states[split] is None else torch.cat([features, torch.from_numpy(states[split])], 1)

        det.bank = make_bank(raw("bank"), cfg, weights=weights)
        scores = {split: None if differences[split] is None else det.bank.score(raw(split)).numpy().astype(np.float32)
                  for split in ("calibration", "val_fit", "val_test")}
        result = calibrate(scores, cfg.threshold, frames)
        det.threshold, det.threshold_info = result.threshold, result.threshold_info
        return det, result

    det, evaluation = build_and_evaluate(base.backbone)
    without = None if camera.baseline_backbone is None else build_and_evaluate(camera.baseline_backbone)[1]
    conditioning = (f" and the {motion.state_key} indices {motion.state_indices} at both ends (weight "
                    f"{motion.state_weight})" if motion.state_key else "")
    timings = {"total_train_s": time.perf_counter() - t_start, "bank_size": len(det.bank)}
    source = camera.report
    report = TrainingReport(
        splits=source.splits, test_source=source.test_source, camera_key=source.camera_key,
        frame_hw=source.frame_hw, roi=source.roi, metrics=evaluation.metrics, scores=evaluation.scores,
        timings=timings, motion={"lag": lag, "state_key": motion.state_key, "state_indices": motion.state_indices,
                                 "state_weight": motion.state_weight if motion.state_key else None},
        score_unit=f"kNN distance of the {lag}-frame difference image's features{conditioning}",
        without_finetuning=None if without is None else without.metrics,
        without_finetuning_scores=None if without is None else without.scores)
    det.extra = {"metrics": evaluation.metrics, "timings": timings}
    return TrainedMember(det, report)
