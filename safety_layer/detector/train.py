"""The training pipeline behind `safety-train-detector`: datasets -> episode splits -> members -> combination.

One camera trains one frame member. Several (`camera_keys`) each train a frame member on the same
episode splits, drawn once from the first camera's frames (`split_datasets`); a temporal or a sharpness
member joins on its camera's split frames, and the members' combination is calibrated last
(docs/decisions/0002-detector-members.md).
"""

import dataclasses
import logging
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from safety_layer.detector.data import STATE_KEY, FrameSet, load_frames, require_local_dataset
from safety_layer.detector.detector import DetectorMember
from safety_layer.detector.multi import (
    COMBINATIONS,
    RANKED_COMBINATIONS,
    MultiCameraDetector,
    motion_member_name,
    sharpness_member_name,
)
from safety_layer.detector.preprocess import validate_roi
from safety_layer.detector.report import TrainingReport, write_report
from safety_layer.detector.splits import EpisodeSplits, SplitFrames, TrainingFrames, split_datasets
from safety_layer.detector.train_config import DatasetSpec, TrainDetectorConfig, check_ranges
from safety_layer.detector.train_ensemble import train_ensemble
from safety_layer.detector.train_frame import TrainedMember, train_frame_member
from safety_layer.detector.train_motion import train_motion_member
from safety_layer.detector.train_sharpness import train_sharpness_member
from safety_layer.labels import ANOMALY_KEY

log = logging.getLogger(__name__)


@dataclass
class TrainedDetector:
    """A training's outcome: the detector, its report, each member's report by member name (none for a
    single camera), and the labelled held-out frames the metrics come from (None without labels)."""

    detector: DetectorMember | MultiCameraDetector
    report: TrainingReport
    member_reports: dict[str, TrainingReport]
    val_test: FrameSet | None


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _given(spec: DatasetSpec) -> bool:
    return bool(spec.repo_id or spec.root)


def _load(spec: DatasetSpec, name: str, cfg: TrainDetectorConfig, camera_key: str) -> FrameSet:
    # The state column the frames carry: the temporal member's conditioning, else LeRobot's default.
    return load_frames(spec.repo_id or f"local/{name}", spec.root, camera_key, spec.episodes, spec.video_backend,
                       cfg.progress, cfg.motion.state_key or STATE_KEY)


def _load_labelled(spec: DatasetSpec, name: str, cfg: TrainDetectorConfig, camera_key: str,
                   nominal: FrameSet) -> FrameSet | None:
    if not _given(spec):
        return None
    frames = _load(spec, name, cfg, camera_key)
    if frames.anomaly is None:
        raise ValueError(f"{name} dataset {spec.root} has no per-frame {ANOMALY_KEY!r} labels")
    if frames.frames.shape[1:] != nominal.frames.shape[1:]:
        raise ValueError(f"{name} frames are {frames.frames.shape[1:]}, nominal ones {nominal.frames.shape[1:]}")
    return frames


def _load_rollouts(cfg: TrainDetectorConfig, camera_key: str, nominal: FrameSet) -> FrameSet | None:
    """The successful episodes of `cfg.rollouts`, or None when none was given."""
    spec = cfg.rollouts
    if not _given(spec):
        return None
    frames = _load(spec, "rollouts", cfg, camera_key)
    if frames.frames.shape[1:] != nominal.frames.shape[1:]:
        raise ValueError(f"rollout frames are {frames.frames.shape[1:]}, nominal ones {nominal.frames.shape[1:]}")
    successful = frames.successful_episodes()
    if len(successful) < 2:
        raise ValueError(f"rollouts {spec.root}: {len(successful)} successful episodes; at least 2 are needed to "
                         "split them between the bank and the threshold's calibration")
    return frames.select_episodes(successful)


def load_training_frames(cfg: TrainDetectorConfig, camera_key: str) -> TrainingFrames:
    """One camera's frames of every dataset `cfg` gives."""
    nominal = _load(cfg.dataset, "nominal", cfg, camera_key)
    return TrainingFrames(nominal, _load_labelled(cfg.val, "val", cfg, camera_key, nominal),
                          _load_labelled(cfg.test, "test", cfg, camera_key, nominal),
                          _load_rollouts(cfg, camera_key, nominal))


def check_inputs(cfg: TrainDetectorConfig) -> None:
    """What can be checked before anything is loaded: every count, rate and choice in range, and every
    dataset given a local directory; each error names its flag."""
    check_ranges(cfg)
    _check_dataset(cfg)


def _check_dataset(cfg: TrainDetectorConfig) -> None:
    """The nominal dataset, and every other one given, is a local dataset directory (never a Hub lookup)."""
    if not _given(cfg.dataset):
        raise ValueError("give the nominal dataset: --dataset.repo_id=local/NAME --dataset.root=DIR")
    for flag, spec in (("dataset", cfg.dataset), ("val", cfg.val), ("test", cfg.test), ("rollouts", cfg.rollouts)):
        if _given(spec):
            require_local_dataset(spec.root, f"--{flag}.root")


def _check_camera_options(cfg: TrainDetectorConfig) -> None:
    """Every region of interest is well formed, and it and `sparse_scaling_cameras` name cameras of the
    nominal dataset, so a misspelt key fails here instead of silently training without the option."""
    if not cfg.camera_rois and not cfg.sparse_scaling_cameras:
        return
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    cameras = LeRobotDatasetMetadata(cfg.dataset.repo_id or "local/nominal", root=cfg.dataset.root).camera_keys
    for option, keys in (("camera_rois", list(cfg.camera_rois)), ("sparse_scaling_cameras", cfg.sparse_scaling_cameras)):
        for key in keys:
            if key not in cameras:
                raise KeyError(f"{option} names {key!r}, which is not a camera of "
                               f"{cfg.dataset.root or cfg.dataset.repo_id} (its cameras: {cameras})")
    for roi in cfg.camera_rois.values():
        validate_roi(roi)


def _frame_indices(frames: TrainingFrames) -> dict[str, tuple[np.ndarray, np.ndarray] | None]:
    """Each dataset's (episode_index, frame_index), what the splits cut along."""
    sets = {"nominal": frames.nominal, "val": frames.val, "test": frames.test, "rollouts": frames.rollouts}
    return {name: None if f is None else (f.episode_index, f.frame_index) for name, f in sets.items()}


@dataclass(frozen=True)
class _SharedSplits:
    """The episode splits a training draws once on its first camera's frames, with those frames' indices."""

    camera_key: str
    frame_indices: dict[str, tuple[np.ndarray, np.ndarray] | None]
    splits: EpisodeSplits

    def check_same_frames(self, key: str, frame_indices: dict[str, tuple[np.ndarray, np.ndarray] | None]) -> None:
        """Every camera's datasets must hold the same frames in the same order (`_frame_indices`), or the
        splits would cut the others elsewhere and the max over members be taken across moments."""
        for name, indices in frame_indices.items():
            first = self.frame_indices[name]
            if (first is None) != (indices is None) or indices is not None and not all(
                    np.array_equal(a, b) for a, b in zip(first, indices, strict=True)):
                raise ValueError(f"{name} frames of {key} and {self.camera_key} are not the same frames; record "
                                 "the cameras in the same datasets")


def _sources(cfg: TrainDetectorConfig, frames: SplitFrames) -> tuple[dict, str]:
    """The report's `splits` and `test_source`."""
    calibration_source = ("none" if frames.calibration is None else
                          f"rollouts {cfg.rollouts.root or cfg.rollouts.repo_id}" if _given(cfg.rollouts)
                          else f"dataset {cfg.dataset.root or cfg.dataset.repo_id}")
    test_source = (f"labelled test dataset {cfg.test.root or cfg.test.repo_id}" if _given(cfg.test)
                   else "validation episodes not used to pick the threshold")
    return frames.episodes(calibration_source), test_source


def _train_camera(cfg: TrainDetectorConfig, camera_key: str, device: torch.device,
                  shared: _SharedSplits | None = None) -> tuple[TrainedMember, SplitFrames, _SharedSplits]:
    """A camera's frame member, on the `shared` splits when given, else on splits drawn from its own
    frames; returns it, its split frames, and the splits it used."""
    torch.manual_seed(cfg.seed)
    t0 = time.perf_counter()
    frames = load_training_frames(cfg, camera_key)
    decode_s = time.perf_counter() - t0
    if shared is None:
        shared = _SharedSplits(camera_key, _frame_indices(frames), split_datasets(
            frames, cfg.threshold.calibration_fraction, cfg.threshold.val_fit_fraction, cfg.seed))
    else:
        shared.check_same_frames(camera_key, _frame_indices(frames))
    split_frames = SplitFrames.of(frames, shared.splits)
    report_splits, test_source = _sources(cfg, split_frames)
    member = train_frame_member(cfg, camera_key, split_frames, report_splits, test_source, device,
                                {"decode_s": decode_s})
    return member, split_frames, shared


def _train_camera_members(cfg: TrainDetectorConfig, camera_key: str, device: torch.device,
                          shared: _SharedSplits | None = None
                          ) -> tuple[dict[str, TrainedMember], SplitFrames, _SharedSplits]:
    """`_train_camera`, then the temporal and sharpness members `cfg` puts on that camera: they need only
    its trunk and frames, so a worker trains them while another camera's frame member is still training
    (docs/decisions/0033-channels-last.md). Returns the members by member name."""
    member, frames, shared = _train_camera(cfg, camera_key, device, shared)
    members = {camera_key: member}
    if cfg.motion.camera_key == camera_key:
        log.info("training the temporal member of camera %s", camera_key)
        members[motion_member_name(camera_key)] = train_motion_member(cfg, member, frames)
    if cfg.sharpness.camera_key == camera_key:
        log.info("fitting the sharpness member of camera %s", camera_key)
        members[sharpness_member_name(camera_key)] = train_sharpness_member(cfg, member, frames)
    return members, frames, shared


def _train_camera_alone(cfg: TrainDetectorConfig, camera_key: str
                        ) -> tuple[dict[str, TrainedMember], SplitFrames, _SharedSplits]:
    """`_train_camera_members` in a worker process of its own: its threads, device and splits set up as
    the parent's would be, so it trains the members a sequential run would."""
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    return _train_camera_members(cfg, camera_key, resolve_device(cfg.device))


def _train_cameras(cfg: TrainDetectorConfig, keys: list[str], device: torch.device
                   ) -> tuple[dict[str, TrainedMember], dict[str, SplitFrames]]:
    """Each camera's members, on episode splits drawn from the first camera's frames: one camera after
    another, or with `cfg.camera_workers` > 1 side by side in worker processes. The members are the same
    either way: a worker draws the splits from the same episodes with the same seed, and that its
    camera's frames are the first camera's is checked as in the sequential run. The frame members come
    first, in camera order, then the temporal member, then the sharpness member."""
    by_camera: dict[str, dict[str, TrainedMember]] = {}
    frames: dict[str, SplitFrames] = {}
    if cfg.camera_workers == 1:
        shared = None
        for key in keys:
            log.info("training the detector of camera %s", key)
            by_camera[key], frames[key], shared = _train_camera_members(cfg, key, device, shared)
    else:
        workers = min(cfg.camera_workers, len(keys))
        log.info("training the detectors of cameras %s, %d at a time", keys, workers)
        # forkserver: a forked child of a process whose torch already ran threads can deadlock.
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("forkserver")) as pool:
            results = dict(zip(keys, pool.map(_train_camera_alone, [cfg] * len(keys), keys), strict=True))
        first = results[keys[0]][2]
        for key in keys:
            by_camera[key], frames[key], shared = results[key]
            first.check_same_frames(key, shared.frame_indices)
    trained = {name: member for members in by_camera.values() for name, member in members.items()}
    order = list(keys)
    if cfg.motion.camera_key is not None:
        order.append(motion_member_name(cfg.motion.camera_key))
    if cfg.sharpness.camera_key is not None:
        order.append(sharpness_member_name(cfg.sharpness.camera_key))
    return {name: trained[name] for name in order}, frames


def train_detector(cfg: TrainDetectorConfig) -> TrainedDetector:
    """One frame member on `cfg.camera_key`."""
    check_inputs(cfg)
    _check_camera_options(cfg)
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    member, frames, _ = _train_camera(cfg, cfg.camera_key, resolve_device(cfg.device))
    return TrainedDetector(member.detector, member.report, {}, frames.val_test)


def _check_multi_camera(cfg: TrainDetectorConfig, keys: list[str]) -> None:
    if cfg.combination not in COMBINATIONS:
        raise ValueError(f"--combination={cfg.combination}: choose one of {sorted(COMBINATIONS)}")
    if cfg.combination in RANKED_COMBINATIONS and cfg.threshold.calibration_fraction <= 0:
        raise ValueError(f"--combination={cfg.combination} ranks each member's scores among its held-out nominal "
                         "calibration scores: keep --threshold.calibration_fraction above 0")
    if len(keys) < 2:
        raise ValueError(f"camera_keys needs >= 2 distinct cameras for a multi-camera detector, got {keys}")
    motion_key, sharpness_key = cfg.motion.camera_key, cfg.sharpness.camera_key
    if motion_key is not None and motion_key not in keys:
        raise ValueError(f"motion.camera_key {motion_key!r} must be one of camera_keys {keys}: the temporal member "
                         "uses that camera's backbone")
    if sharpness_key is not None and sharpness_key not in keys:
        raise ValueError(f"sharpness.camera_key {sharpness_key!r} must be one of camera_keys {keys}: the sharpness "
                         "member uses that camera's frames and episode splits")
    if cfg.motion.state_key is not None and not (cfg.motion.state_indices and cfg.motion.state_weight > 0):
        raise ValueError(f"--motion.state_key={cfg.motion.state_key} needs --motion.state_indices='[...]' (which "
                         f"of its values to condition on) and --motion.state_weight > 0, got "
                         f"{cfg.motion.state_indices} and {cfg.motion.state_weight}")


def train_multi_camera(cfg: TrainDetectorConfig) -> TrainedDetector:
    """A frame member per `cfg.camera_keys`, on episode splits drawn once and shared, the temporal and
    sharpness members `cfg` names, and their combination."""
    keys = list(dict.fromkeys(cfg.camera_keys or []))
    _check_multi_camera(cfg, keys)
    check_inputs(cfg)
    _check_camera_options(cfg)
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    members, frames = _train_cameras(cfg, keys, resolve_device(cfg.device))
    det, report = train_ensemble(cfg, members, frames)
    return TrainedDetector(det, report, {name: m.report for name, m in members.items()}, frames[keys[0]].val_test)


def train(cfg: TrainDetectorConfig) -> TrainedDetector:
    """A multi-camera detector when `cfg.camera_keys` names cameras, else a single frame member."""
    for option, member, camera_key in (("motion", "a temporal member", cfg.motion.camera_key),
                                       ("sharpness", "a sharpness member", cfg.sharpness.camera_key)):
        if camera_key is not None and not cfg.camera_keys:
            raise ValueError(f"{member} (--{option}.camera_key) is judged beside frame detectors: give "
                             "--camera_keys='[...]' with that camera among them")
    return train_multi_camera(cfg) if cfg.camera_keys else train_detector(cfg)


def save_training(trained: TrainedDetector, cfg: TrainDetectorConfig) -> Path:
    """Writes the detector to `cfg.output_dir` with its training config, its report beside it and each
    member's report in the member's directory."""
    out = Path(cfg.output_dir)
    config = dataclasses.asdict(cfg)
    trained.detector.extra["train_config"] = config
    trained.detector.save_pretrained(out)
    for name, member_report in trained.member_reports.items():
        member_config = {**config, "camera_key": member_report.camera_key, "camera_keys": None}
        write_report(member_report, out / trained.report.members[name], member_config, trained.val_test)
    write_report(trained.report, out, config, trained.val_test)
    return out
