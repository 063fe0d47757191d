"""Training a frame member (`AnomalyDetector`) on one camera's split frames: DINO fine-tuning of the
trunk, the memory bank of nominal features, and its threshold (docs/decisions/0001-detector-recipe.md)."""

import copy
import time
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from safety_layer.detector.backbone import FEATURE_DIMS, ResNetTrunk, build_backbone, feature_dim
from safety_layer.detector.bank import MemoryBank, k_center_greedy
from safety_layer.detector.calibration import Calibration, calibrate
from safety_layer.detector.data import FrameSet
from safety_layer.detector.detector import AnomalyDetector, DetectorMember
from safety_layer.detector.dino import train_dino
from safety_layer.detector.patch_bank import PatchBank
from safety_layer.detector.preprocess import crop_roi, validate_roi
from safety_layer.detector.report import TrainingReport
from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.detector.splits import SplitFrames
from safety_layer.detector.train_config import TrainDetectorConfig


@dataclass
class TrainedMember:
    """A trained member, its report, and for a fine-tuned frame member the trunk before fine-tuning when
    the training compared the two (a temporal member on its camera is then compared alike)."""

    detector: DetectorMember
    report: TrainingReport
    baseline_backbone: ResNetTrunk | None = None


def make_bank(raw: torch.Tensor, cfg: TrainDetectorConfig, sparse_scaling: bool = False,
              weights: torch.Tensor | None = None) -> MemoryBank:
    """The memory bank of raw features (`weights`: `MemoryBank.from_raw_features`'s), coreset-reduced when
    `cfg.bank.coreset_size` caps it."""
    bank_kwargs = dict(index_type=cfg.bank.index, k=cfg.bank.k, ivf_nlist=cfg.bank.ivf_nlist,
                       ivf_nprobe=cfg.bank.ivf_nprobe, hnsw_m=cfg.bank.hnsw_m, sparse_scaling=sparse_scaling)
    if cfg.bank.coreset_size is not None and cfg.bank.coreset_size < len(raw):
        full = MemoryBank.from_raw_features(raw, weights)
        keep = k_center_greedy(full.features, cfg.bank.coreset_size, seed=cfg.seed)
        return MemoryBank(full.features[keep], full.mean, full.std, **bank_kwargs)
    return MemoryBank.from_raw_features(raw, weights, **bank_kwargs)


def extract(det: AnomalyDetector, frames: np.ndarray, progress: bool, desc: str) -> torch.Tensor:
    chunk = det.batch_size * 4
    return torch.cat([det.features(frames[i : i + chunk])
                      for i in tqdm(range(0, len(frames), chunk), desc=desc, disable=not progress)])


def _score_frames(det: AnomalyDetector, frames: FrameSet | None, progress: bool, desc: str) -> np.ndarray | None:
    if frames is None or len(frames) == 0:
        return None
    return det.bank.score(extract(det, frames.frames, progress, desc)).numpy().astype(np.float32)


def _build_detector(backbone: ResNetTrunk, cfg: TrainDetectorConfig, camera_key: str, bank_frames: FrameSet,
                    frame_hw: tuple[int, int], device: torch.device) -> tuple[AnomalyDetector, dict]:
    """Extracts bank features and builds the (optionally coreset-reduced) memory bank."""
    # A detector with a placeholder bank, so bank features go through exactly the scoring path.
    det = AnomalyDetector(
        backbone, MemoryBank.from_raw_features(torch.zeros(2, feature_dim(cfg.backbone.arch, backbone.feature_layer))),
        arch=cfg.backbone.arch, camera_key=camera_key, frame_hw=frame_hw, image_size=cfg.backbone.image_size,
        debounce_n=cfg.threshold.debounce_n, debounce_m=cfg.threshold.debounce_m, batch_size=cfg.batch_size,
        device=device, roi=cfg.camera_rois.get(camera_key),
    )
    t0 = time.perf_counter()
    raw = extract(det, bank_frames.frames, cfg.progress, "bank features")
    t_features = time.perf_counter() - t0
    t0 = time.perf_counter()
    det.bank = make_bank(raw, cfg, sparse_scaling=camera_key in cfg.sparse_scaling_cameras)
    return det, {"bank_features_s": t_features, "bank_build_s": time.perf_counter() - t0,
                 "bank_frames": int(len(raw)), "bank_size": len(det.bank)}


# Held-out frames whose patches set a patch bank's unit: 100 frames give thousands of patches, plenty for
# its 0.99 quantile, and each costs a search of the whole patch bank.
PATCH_CALIBRATION_FRAMES = 100


def _evenly(frames: FrameSet, n: int) -> np.ndarray:
    """At most `n` of the frames, evenly spaced."""
    return frames.frames[np.unique(np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int))]


def build_patch_bank(det: AnomalyDetector, cfg: TrainDetectorConfig, bank_frames: FrameSet,
                     calibration: FrameSet | None) -> PatchBank:
    """The patch bank of `det`'s anomaly maps, from up to `patch_bank.max_frames` bank frames, its unit the
    `patch_bank.quantile` of up to `PATCH_CALIBRATION_FRAMES` held-out nominal calibration frames' patches
    (1 without a calibration split)."""
    pcfg = cfg.patch_bank
    patch_bank = PatchBank.build(det.feature_maps(_evenly(bank_frames, pcfg.max_frames)), pcfg.size,
                                 pcfg.sampling, cfg.seed)
    if calibration is not None and len(calibration):
        patch_bank.calibrate(det.feature_maps(_evenly(calibration, PATCH_CALIBRATION_FRAMES)), pcfg.quantile)
    return patch_bank


def _evaluate(det: AnomalyDetector, cfg: TrainDetectorConfig, frames: SplitFrames) -> Calibration:
    """Scores every held-out split and calibrates `det` on them."""
    scores = {split: _score_frames(det, split_frames, cfg.progress, f"score {split}")
              for split, split_frames in frames.scored().items()}
    result = calibrate(scores, cfg.threshold, frames)
    det.threshold, det.threshold_info = result.threshold, result.threshold_info
    return result


def views_per_second(det: AnomalyScorer, views: dict[str, np.ndarray], repeats: int = 30) -> float:
    """Observations per second the safety layer's call (`score_views` on one frame per camera) sustains."""
    det.score_views(views)
    t0 = time.perf_counter()
    for _ in range(repeats):
        det.score_views(views)
    return repeats / (time.perf_counter() - t0)


def train_frame_member(cfg: TrainDetectorConfig, camera_key: str, frames: SplitFrames, splits: dict,
                       test_source: str, device: torch.device, timings: dict) -> TrainedMember:
    """Fine-tunes a trunk on the bank frames (with DINO when enabled), builds the bank of every
    `bank.frame_stride`-th of them and calibrates the threshold on the held-out splits; with
    `compare_without_finetuning`, the same without fine-tuning as well. `timings` (the frames' decoding)
    are carried into the report's."""
    t_start = time.perf_counter()
    bank = frames.bank
    frame_hw = tuple(bank.frames.shape[1:3])
    roi = validate_roi(cfg.camera_rois.get(camera_key))
    bank_frames = bank.select(np.arange(len(bank)) % cfg.bank.frame_stride == 0)
    backbone = build_backbone(cfg.backbone.arch, cfg.backbone.init, cfg.backbone.weights_path,
                              cfg.backbone.feature_layer)
    timings = dict(timings)
    without = baseline_backbone = dino = None
    if cfg.dino.enabled and cfg.compare_without_finetuning:
        baseline, _ = _build_detector(copy.deepcopy(backbone), cfg, camera_key, bank_frames, frame_hw, device)
        without, baseline_backbone = _evaluate(baseline, cfg, frames), baseline.backbone
    if cfg.dino.enabled:
        dino = train_dino(backbone, FEATURE_DIMS[cfg.backbone.arch], crop_roi(bank.frames, roi),
                          cfg.backbone.image_size, cfg.dino, device, cfg.seed, cfg.progress)
        timings["dino_s"] = dino["seconds"]
    det, bank_timings = _build_detector(backbone, cfg, camera_key, bank_frames, frame_hw, device)
    timings.update(bank_timings)
    if cfg.patch_bank.enabled:
        t0 = time.perf_counter()
        det.patch_bank = build_patch_bank(det, cfg, bank_frames, frames.calibration)
        timings["patch_bank_s"] = time.perf_counter() - t0
    evaluation = _evaluate(det, cfg, frames)
    timings["total_train_s"] = timings.get("decode_s", 0.0) + time.perf_counter() - t_start
    timings["single_frame_fps"] = views_per_second(det, {camera_key: bank.frames[:1]})
    report = TrainingReport(
        splits=splits, test_source=test_source, camera_key=camera_key, frame_hw=list(frame_hw),
        metrics=evaluation.metrics, scores=evaluation.scores, timings=timings, roi=None if roi is None else list(roi),
        dino=dino, without_finetuning=None if without is None else without.metrics,
        without_finetuning_scores=None if without is None else without.scores)
    det.extra = {"metrics": evaluation.metrics, "timings": timings,
                 "training": {"dino": dino, "backbone": vars(cfg.backbone), "seed": cfg.seed}}
    return TrainedMember(det, report, baseline_backbone)
