"""The training pipeline behind `safety-train-detector`: data -> (DINO) -> bank -> threshold -> metrics.

Episodes, not frames, are split: frames of one rollout are near-duplicates, so a frame-level split
would put a test frame's twin in the bank or in the threshold's fitting set.
"""

import copy
import logging
import math
import time
from dataclasses import dataclass, field, replace
from types import SimpleNamespace

import numpy as np
import torch
from tqdm import tqdm

from safety_layer.detector.backbone import FEATURE_DIMS, build_backbone, feature_dim
from safety_layer.detector.bank import MemoryBank, k_center_greedy
from safety_layer.detector.data import STATE_KEY, FrameSet, load_frames
from safety_layer.detector.detector import AnomalyDetector
from safety_layer.detector.dino import DinoConfig, train_dino
from safety_layer.detector.metrics import frame_metrics, per_type_metrics, rollout_metrics
from safety_layer.detector.motion import MotionDetector, lagged_differences, lagged_states
from safety_layer.detector.multi import (
    COMBINATIONS,
    RANKED_COMBINATIONS,
    MultiCameraDetector,
    combined_score,
    member_dirname,
    member_units,
    motion_member_name,
    sharpness_member_name,
)
from safety_layer.detector.preprocess import crop_roi, validate_roi
from safety_layer.detector.release import ReleaseCheckConfig, fit_release_check
from safety_layer.detector.sharpness import SharpnessDetector
from safety_layer.detector.threshold import (
    ThresholdResult,
    conformal_threshold,
    max_f1_threshold,
    rollout_conformal_threshold,
    start_conformal_threshold,
)

log = logging.getLogger(__name__)


@dataclass
class DatasetSpec:
    repo_id: str | None = None
    root: str | None = None
    episodes: list[int] | None = None
    video_backend: str = "pyav"


@dataclass
class BackboneConfig:
    arch: str = "resnet18"
    init: str = "random"  # random | imagenet | file
    weights_path: str | None = None
    # Side of the square network input; camera frames are resized to it.
    image_size: int = 96
    # Which stage's pooled output the memory bank holds (layer1..layer4); DINO trains the whole trunk.
    feature_layer: str = "layer4"


@dataclass
class BankConfig:
    index: str = "exact"  # exact | flat | ivf | hnsw
    k: int = 1
    # Use every n-th nominal frame in the bank (consecutive frames are near-duplicates).
    frame_stride: int = 1
    # Cap the bank with k-center greedy coreset subsampling; None keeps every frame.
    coreset_size: int | None = None
    ivf_nlist: int | None = None
    ivf_nprobe: int = 8
    hnsw_m: int = 32


@dataclass
class ThresholdConfig:
    # auto: max_f1 when labelled anomalies are available for fitting, else conformal.
    method: str = "auto"
    false_alarm_rate: float = 0.01
    # Per-episode rate for the `conformal_rollout` candidate: the share of held-out nominal episodes in
    # which the debounced alarm may fire. Needs >= 1/rate - 1 calibration episodes; None skips it.
    rollout_false_alarm_rate: float | None = 0.05
    # Per-episode rate for the `start` candidate: a quantile of the held-out nominal episodes' first
    # frames, which the safety layer's start check judges an episode's first frame against (the robot
    # still at its start pose). Needs >= 1/rate - 1 calibration episodes; None skips it.
    start_false_alarm_rate: float | None = 0.05
    # Fraction of nominal episodes held out of the bank for conformal calibration and nominal TNR: of
    # `rollouts` when given, else of `dataset`.
    calibration_fraction: float = 0.2
    # Fraction of labelled validation episodes used to pick the threshold; the rest is the test set.
    val_fit_fraction: float = 0.5
    debounce_n: int = 2
    debounce_m: int = 3


@dataclass
class MotionConfig:
    # Adds a temporal member on this camera (one of `camera_keys`, a fixed one): the change over `lag`
    # frames, judged against the nominal episodes' changes, with that camera's fine-tuned backbone and
    # region of interest. None: no temporal member.
    camera_key: str | None = None
    lag: int = 3
    # Conditions the temporal member on the robot's state (`MotionDetector`): these indices of this state
    # key at the newest frame and `lag` frames earlier join each difference's features, so it is judged
    # against nominal differences of the same arm motion. The bowl scene: '[0,1,2,6]', the end effector's
    # position and the gripper's opening. None: image features only.
    state_key: str | None = None
    state_indices: list[int] = field(default_factory=list)
    # The state's share of the nearest-neighbour distance: its z-scored dimensions are multiplied by this.
    state_weight: float = 4.0


@dataclass
class SharpnessConfig:
    # Adds a sharpness member on this camera (one of `camera_keys`, e.g. the wrist camera): how far a
    # frame's fine detail falls below the nominal frames' (`SharpnessDetector`), which catches the blur
    # DINO's augmentations train the frame members to ignore. None: no sharpness member.
    camera_key: str | None = None
    # The member's own per-frame false-alarm rate, whose conformal quantile is its unit in the combination.
    # Blurred frames lie far above every nominal one, so a small share of the false alarms suffices; at
    # the other members' 1 % its nominal tail raised the combined threshold and cost them recall (ACT's
    # build: rollout TPR 0.844 at TNR 0.917 against 0.875 at 0.938 at 0.1 %). Needs >= 999 calibration
    # frames at 0.001.
    false_alarm_rate: float = 0.001


@dataclass
class TrainDetectorConfig:
    dataset: DatasetSpec = field(default_factory=DatasetSpec)
    val: DatasetSpec = field(default_factory=DatasetSpec)
    # Optional labelled test set: when given, all of `val` fits the threshold and metrics come from here.
    test: DatasetSpec = field(default_factory=DatasetSpec)
    # Optional nominal rollouts of the policy the detector will guard (`bowl-record --policy.path=...`).
    # A policy's frames differ from the demonstrations' (other heights, pauses, releases), and a threshold
    # calibrated on demonstrations alone alarms on them. Its successful episodes are split: a
    # `threshold.calibration_fraction` calibrates the threshold, the rest joins `dataset` in the bank.
    rollouts: DatasetSpec = field(default_factory=DatasetSpec)
    camera_key: str = "observation.images.wrist"
    # Several cameras (overrides camera_key): one detector per camera, trained alike on the same episode
    # splits, judged together (`MultiCameraDetector`: anomalous iff any camera is, in units of its own
    # nominal quantile). E.g. '[observation.images.wrist,observation.images.scene]'.
    camera_keys: list[str] | None = None
    # The part of a camera's frame the detector looks at, [top, left, bottom, right] as fractions, by
    # camera key; cameras not named use the whole frame. A fixed camera whose upper half shows only the
    # moving arm and the background judges the workspace better from the lower half: the arm's poses no
    # longer dominate the nearest-neighbour distance, and a bowl is a larger share of the pooled feature.
    camera_rois: dict[str, list[float]] = field(default_factory=dict)
    # Cameras whose frame member scales its score down where its bank is sparse (`MemoryBank`,
    # `sparse_scaling`); the others, and temporal members, keep the plain nearest-neighbour distance.
    sparse_scaling_cameras: list[str] = field(default_factory=list)
    # How several members' scores are judged together (`MultiCameraDetector`): `max_ratio` divides each
    # by its own 1 % nominal quantile; `min_p` ranks each among its own calibration scores (a conformal
    # p-value), which puts the members in the same units over their whole range; `rank_ratio` ranks below
    # that quantile and divides from it on (safety_layer/configs/detector/cpu-small.yaml's choice).
    combination: str = "max_ratio"
    output_dir: str = "outputs/detector"
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    dino: DinoConfig = field(default_factory=DinoConfig)
    bank: BankConfig = field(default_factory=BankConfig)
    threshold: ThresholdConfig = field(default_factory=ThresholdConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    sharpness: SharpnessConfig = field(default_factory=SharpnessConfig)
    release: ReleaseCheckConfig = field(default_factory=ReleaseCheckConfig)
    # Also evaluate the same backbone without DINO fine-tuning, to measure what fine-tuning buys.
    compare_without_finetuning: bool = True
    device: str = "auto"
    seed: int = 0
    num_threads: int | None = None
    batch_size: int = 64
    progress: bool = True


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def held_out_count(n_episodes: int, fraction: float) -> int:
    """How many of `n_episodes` (>= 2) `split_episodes` holds out: `fraction` of them, at least one on
    each side."""
    return min(n_episodes - 1, max(1, round(fraction * n_episodes)))


def split_episodes(episodes: np.ndarray, fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(rest, held_out): a random `fraction` of episodes, at least one on each side."""
    episodes = rng.permutation(episodes)
    n_held = held_out_count(len(episodes), fraction)
    return np.sort(episodes[n_held:]), np.sort(episodes[:n_held])


def split_labelled(val: FrameSet, fit_fraction: float, rng) -> tuple[FrameSet, FrameSet]:
    """Splits validation episodes into threshold-fitting and test sets, stratified by anomalous/nominal."""
    anomalous_eps = np.unique(val.episode_index[val.anomaly])
    nominal_eps = np.setdiff1d(val.episodes, anomalous_eps)
    fit, test = [], []
    for group in (anomalous_eps, nominal_eps):
        if len(group) >= 2:
            rest, held = split_episodes(group, 1.0 - fit_fraction, rng)
            fit.extend(rest)
            test.extend(held)
        else:
            fit.extend(group)
    if not test:
        raise ValueError("the validation set needs at least 2 episodes to keep a held-out test split")
    return val.select_episodes(fit), val.select_episodes(test)


def choose_threshold(cfg: ThresholdConfig, calibration: FrameSet | None, calibration_scores, fit: FrameSet | None,
                     fit_scores) -> tuple:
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


def build_detector(backbone, cfg: TrainDetectorConfig, bank_frames: FrameSet, frame_hw, device) -> tuple:
    """Extracts bank features and builds the (optionally coreset-reduced) memory bank."""
    # A detector with a placeholder bank, so bank features go through exactly the scoring path.
    probe = AnomalyDetector(
        backbone, MemoryBank.from_raw_features(torch.zeros(2, feature_dim(cfg.backbone.arch, backbone.feature_layer))),
        arch=cfg.backbone.arch, camera_key=cfg.camera_key, frame_hw=frame_hw, image_size=cfg.backbone.image_size,
        debounce_n=cfg.threshold.debounce_n, debounce_m=cfg.threshold.debounce_m, batch_size=cfg.batch_size,
        device=device, roi=cfg.camera_rois.get(cfg.camera_key),
    )
    t0 = time.perf_counter()
    raw = extract(probe, bank_frames.frames, cfg.progress, "bank features")
    t_features = time.perf_counter() - t0
    t0 = time.perf_counter()
    probe.bank = make_bank(raw, cfg, sparse_scaling=cfg.camera_key in cfg.sparse_scaling_cameras)
    return probe, {"bank_features_s": t_features, "bank_build_s": time.perf_counter() - t0,
                   "bank_frames": int(len(raw)), "bank_size": len(probe.bank)}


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


def score_frames(det: AnomalyDetector, frames: FrameSet | None, progress: bool, desc: str) -> np.ndarray | None:
    if frames is None or len(frames) == 0:
        return None
    return det.bank.score(extract(det, frames.frames, progress, desc)).numpy().astype(np.float32)


def evaluate(det, cfg, calibration, val_fit, val_test) -> dict:
    """Scores every split, picks the threshold, and computes the held-out metrics."""
    scores = {
        "calibration": score_frames(det, calibration, cfg.progress, "score calibration"),
        "val_fit": score_frames(det, val_fit, cfg.progress, "score val (fit)"),
        "val_test": score_frames(det, val_test, cfg.progress, "score val (test)"),
    }
    return evaluate_scores(det, scores, cfg.threshold, calibration, val_fit, val_test)


def evaluate_scores(det, scores: dict, cfg: ThresholdConfig, calibration, val_fit, val_test) -> dict:
    """Picks `det`'s threshold from the splits' scores and computes the held-out metrics."""
    # In float64, as the layer compares: against float32 scores a threshold just above one of them would
    # round back onto it, and the metrics would count as alarms frames the layer lets pass.
    scores = {k: None if v is None else np.asarray(v, dtype=np.float64) for k, v in scores.items()}
    chosen, candidates = choose_threshold(cfg, calibration, scores["calibration"], val_fit, scores["val_fit"])
    det.threshold = chosen.value
    n, m = cfg.debounce_n, cfg.debounce_m
    det.threshold_info = {"method": chosen.method, "params": chosen.params, "stats": chosen.stats,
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
    if val_test is not None:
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
    return {"metrics": result, "scores": scores}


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


def single_frame_fps(det: AnomalyDetector, frame: np.ndarray, repeats: int = 30) -> float:
    return single_view_set_fps(det, {det.camera_key: frame[None]}, repeats)


def single_view_set_fps(det, views: dict[str, np.ndarray], repeats: int = 30) -> float:
    """Observations per second the safety layer's call (`score_views` on one frame per camera) sustains."""
    det.score_views(views)
    t0 = time.perf_counter()
    for _ in range(repeats):
        det.score_views(views)
    return repeats / (time.perf_counter() - t0)


def _state_key(cfg: TrainDetectorConfig) -> str:
    """The state column the frame sets carry: the temporal member's conditioning, else LeRobot's default."""
    return cfg.motion.state_key or STATE_KEY


def _load_labelled(spec: DatasetSpec, name: str, cfg: TrainDetectorConfig, nominal: FrameSet) -> FrameSet | None:
    if not (spec.repo_id or spec.root):
        return None
    frames = load_frames(spec.repo_id or f"local/{name}", spec.root, cfg.camera_key, spec.episodes,
                         spec.video_backend, cfg.progress, _state_key(cfg))
    if frames.anomaly is None:
        raise ValueError(f"{name} dataset {spec.root} has no per-frame 'safety.anomaly' labels")
    if frames.frames.shape[1:] != nominal.frames.shape[1:]:
        raise ValueError(f"{name} frames are {frames.frames.shape[1:]}, nominal ones {nominal.frames.shape[1:]}")
    return frames


def _load_rollouts(cfg: TrainDetectorConfig, nominal: FrameSet) -> FrameSet | None:
    """The successful episodes of `cfg.rollouts`, or None when none was given."""
    spec = cfg.rollouts
    if not (spec.repo_id or spec.root):
        return None
    frames = load_frames(spec.repo_id or "local/rollouts", spec.root, cfg.camera_key, spec.episodes,
                         spec.video_backend, cfg.progress, _state_key(cfg))
    if frames.frames.shape[1:] != nominal.frames.shape[1:]:
        raise ValueError(f"rollout frames are {frames.frames.shape[1:]}, nominal ones {nominal.frames.shape[1:]}")
    successful = frames.successful_episodes()
    if len(successful) < 2:
        raise ValueError(f"rollouts {spec.root}: {len(successful)} successful episodes; at least 2 are needed to "
                         "split them between the bank and the threshold's calibration")
    return frames.select_episodes(successful)


def _check_camera_options(cfg: TrainDetectorConfig) -> None:
    """Every region of interest is well formed, and it, `sparse_scaling_cameras` and `release.camera_key`
    name cameras of the nominal dataset, so a misspelt key fails here instead of silently training
    without the option."""
    release_cameras = [] if cfg.release.camera_key is None else [cfg.release.camera_key]
    if not cfg.camera_rois and not cfg.sparse_scaling_cameras and not release_cameras:
        return
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    cameras = LeRobotDatasetMetadata(cfg.dataset.repo_id or "local/nominal", root=cfg.dataset.root).camera_keys
    for option, keys in (("camera_rois", list(cfg.camera_rois)), ("sparse_scaling_cameras", cfg.sparse_scaling_cameras),
                         ("release.camera_key", release_cameras)):
        for key in keys:
            if key not in cameras:
                raise KeyError(f"{option} names {key!r}, which is not a camera of "
                               f"{cfg.dataset.root or cfg.dataset.repo_id} (its cameras: {cameras})")
    for roi in cfg.camera_rois.values():
        validate_roi(roi)


def train_detector(cfg: TrainDetectorConfig) -> tuple[AnomalyDetector, dict]:
    """Runs the whole pipeline; returns the detector and a report dict (metrics, timings, scores)."""
    if not cfg.dataset.repo_id and not cfg.dataset.root:
        raise ValueError("give the nominal dataset: --dataset.repo_id=local/NAME --dataset.root=DIR")
    _check_camera_options(cfg)
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    device = resolve_device(cfg.device)
    timings: dict[str, float] = {}
    t_start = time.perf_counter()

    t0 = time.perf_counter()
    nominal = load_frames(cfg.dataset.repo_id or "local/nominal", cfg.dataset.root, cfg.camera_key,
                          cfg.dataset.episodes, cfg.dataset.video_backend, cfg.progress, _state_key(cfg))
    val, test = (_load_labelled(spec, name, cfg, nominal) for spec, name in ((cfg.val, "val"), (cfg.test, "test")))
    rollouts = _load_rollouts(cfg, nominal)
    timings["decode_s"] = time.perf_counter() - t0
    frame_hw = tuple(nominal.frames.shape[1:3])
    roi = validate_roi(cfg.camera_rois.get(cfg.camera_key))

    if rollouts is not None:
        bank_eps, calib_eps = split_episodes(rollouts.episodes, cfg.threshold.calibration_fraction, rng)
        train, calibration = nominal.concat(rollouts.select_episodes(bank_eps)), rollouts.select_episodes(calib_eps)
    elif len(nominal.episodes) >= 2 and cfg.threshold.calibration_fraction > 0:
        train_eps, calib_eps = split_episodes(nominal.episodes, cfg.threshold.calibration_fraction, rng)
        train, calibration = nominal.select_episodes(train_eps), nominal.select_episodes(calib_eps)
    elif val is not None:
        train, calibration = nominal, None
    else:
        raise ValueError("with no validation set the nominal dataset needs >= 2 episodes, so that some can be "
                         "held out to calibrate the threshold")
    if test is not None:
        val_fit, val_test = val, test
    elif val is not None:
        val_fit, val_test = split_labelled(val, cfg.threshold.val_fit_fraction, rng)
    else:
        val_fit, val_test = None, None
    bank_frames = train.select(np.arange(len(train)) % cfg.bank.frame_stride == 0)

    backbone = build_backbone(cfg.backbone.arch, cfg.backbone.init, cfg.backbone.weights_path,
                              cfg.backbone.feature_layer)
    report: dict = {"splits": {
        "bank_episodes": train.episodes.tolist(),
        "calibration_episodes": [] if calibration is None else calibration.episodes.tolist(),
        "calibration_source": ("none" if calibration is None else
                               f"rollouts {cfg.rollouts.root or cfg.rollouts.repo_id}" if rollouts is not None
                               else f"dataset {cfg.dataset.root or cfg.dataset.repo_id}"),
        "val_fit_episodes": [] if val_fit is None else val_fit.episodes.tolist(),
        "val_test_episodes": [] if val_test is None else val_test.episodes.tolist(),
    }}
    if cfg.dino.enabled and cfg.compare_without_finetuning:
        baseline, _ = build_detector(copy.deepcopy(backbone), cfg, bank_frames, frame_hw, device)
        without = evaluate(baseline, cfg, calibration, val_fit, val_test)
        report["without_finetuning"], report["without_finetuning_scores"] = without["metrics"], without["scores"]
        report["without_finetuning_backbone"] = baseline.backbone
    if cfg.dino.enabled:
        report["dino"] = train_dino(backbone, FEATURE_DIMS[cfg.backbone.arch], crop_roi(train.frames, roi),
                                    cfg.backbone.image_size, cfg.dino, device, cfg.seed, cfg.progress)
        timings["dino_s"] = report["dino"]["seconds"]
    det, bank_timings = build_detector(backbone, cfg, bank_frames, frame_hw, device)
    timings.update(bank_timings)
    evaluation = evaluate(det, cfg, calibration, val_fit, val_test)
    if cfg.release.camera_key == cfg.camera_key:
        t0 = time.perf_counter()
        evaluation["metrics"]["release_check"] = fit_release_check(det, train, calibration, cfg.release, val_test)
        timings["release_check_s"] = time.perf_counter() - t0
    timings["total_train_s"] = time.perf_counter() - t_start
    timings["single_frame_fps"] = single_frame_fps(det, nominal.frames[0])
    report["test_source"] = (f"labelled test dataset {cfg.test.root or cfg.test.repo_id}" if test is not None
                             else "validation episodes not used to pick the threshold")
    report.update(metrics=evaluation["metrics"], scores=evaluation["scores"], timings=timings,
                  val_test=val_test, camera_key=cfg.camera_key, frame_hw=list(frame_hw),
                  roi=None if roi is None else list(roi),
                  frame_sets={"bank": train, "calibration": calibration, "val_fit": val_fit, "val_test": val_test})
    det.extra = {"metrics": evaluation["metrics"], "timings": timings,
                 "training": {"dino": report.get("dino"), "backbone": vars(cfg.backbone), "seed": cfg.seed}}
    return det, report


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


def train_motion_member(cfg: TrainDetectorConfig, camera: AnomalyDetector, camera_report: dict) -> tuple:
    """A temporal member on a trained camera member's backbone, region of interest and episode splits:
    its bank holds the lagged differences of the bank episodes; it is calibrated and evaluated on the
    same held-out episodes. Returns (MotionDetector, its report, laid out like a camera's)."""
    t_start = time.perf_counter()
    sets, lag, motion = camera_report["frame_sets"], cfg.motion.lag, cfg.motion
    differences = {split: _differences(frames, lag) for split, frames in sets.items()}
    states = {split: None if frames is None or len(frames) == 0 else _states(frames, motion, split)
              for split, frames in sets.items()}
    n_state = 0 if motion.state_key is None else 2 * len(motion.state_indices)
    # Image dimensions keep their z-scored unit; the state's are scaled by its weight.
    weights = None if motion.state_key is None else torch.cat(
        [torch.ones(camera.feature_dim), torch.full((n_state,), float(motion.state_weight))])

    def build_and_evaluate(backbone) -> tuple[MotionDetector, dict]:
        det = MotionDetector(
            copy.deepcopy(backbone), MemoryBank.from_raw_features(torch.zeros(2, camera.feature_dim + n_state)),
            lag=lag, state_key=motion.state_key, state_indices=motion.state_indices or None,
            arch=camera.arch, camera_key=camera.camera_key, frame_hw=camera.frame_hw, image_size=camera.image_size,
            debounce_n=cfg.threshold.debounce_n, debounce_m=cfg.threshold.debounce_m, batch_size=cfg.batch_size,
            device=camera.device, roi=camera.roi)

        def raw(split: str) -> torch.Tensor:
            features = extract(det, differences[split], cfg.progress, f"motion {split} features")
            return features if states[split] is None else torch.cat([features, torch.from_numpy(states[split])], 1)

        det.bank = make_bank(raw("bank"), cfg, weights=weights)
        scores = {split: None if differences[split] is None else det.bank.score(raw(split)).numpy().astype(np.float32)
                  for split in ("calibration", "val_fit", "val_test")}
        return det, evaluate_scores(det, scores, cfg.threshold, sets["calibration"], sets["val_fit"],
                                    sets["val_test"])

    det, evaluation = build_and_evaluate(camera.backbone)
    report = {key: camera_report[key] for key in ("splits", "test_source", "val_test", "camera_key", "frame_hw",
                                                  "roi", "frame_sets")}
    conditioning = (f" and the {motion.state_key} indices {motion.state_indices} at both ends (weight "
                    f"{motion.state_weight})" if motion.state_key else "")
    report.update(metrics=evaluation["metrics"], scores=evaluation["scores"],
                  motion={"lag": lag, "state_key": motion.state_key, "state_indices": motion.state_indices,
                          "state_weight": motion.state_weight if motion.state_key else None},
                  score_unit=f"kNN distance of the {lag}-frame difference image's features{conditioning}")
    if "without_finetuning_backbone" in camera_report:
        _, without = build_and_evaluate(camera_report["without_finetuning_backbone"])
        report["without_finetuning"], report["without_finetuning_scores"] = without["metrics"], without["scores"]
    report["timings"] = {"total_train_s": time.perf_counter() - t_start, "bank_size": len(det.bank)}
    det.extra = {"metrics": evaluation["metrics"], "timings": report["timings"]}
    return det, report


def train_sharpness_member(cfg: TrainDetectorConfig, camera: AnomalyDetector, camera_report: dict) -> tuple:
    """A sharpness member on a trained camera member's region of interest and episode splits: its
    statistics come from the bank episodes; it is calibrated and evaluated on the same held-out episodes.
    Returns (SharpnessDetector, its report, laid out like a camera's)."""
    t_start = time.perf_counter()
    sets = camera_report["frame_sets"]
    det = SharpnessDetector.fit(sets["bank"].frames, camera_key=camera.camera_key, frame_hw=camera.frame_hw,
                                roi=camera.roi, debounce_n=cfg.threshold.debounce_n,
                                debounce_m=cfg.threshold.debounce_m)
    scores = {split: None if sets[split] is None or len(sets[split]) == 0 else det.score(sets[split].frames)
              for split in ("calibration", "val_fit", "val_test")}
    own_rate = replace(cfg.threshold, false_alarm_rate=cfg.sharpness.false_alarm_rate)
    evaluation = evaluate_scores(det, scores, own_rate, sets["calibration"], sets["val_fit"], sets["val_test"])
    report = {key: camera_report[key] for key in ("splits", "test_source", "val_test", "camera_key", "frame_hw",
                                                  "roi", "frame_sets")}
    report.update(metrics=evaluation["metrics"], scores=evaluation["scores"],
                  score_unit="largest shortfall of log detail energy below the nominal mean, in nominal stds")
    if "without_finetuning" in camera_report:  # nothing to fine-tune: the same member either way
        report["without_finetuning"], report["without_finetuning_scores"] = evaluation["metrics"], evaluation["scores"]
    report["timings"] = {"total_train_s": time.perf_counter() - t_start, "bank_frames": len(sets["bank"])}
    det.extra = {"metrics": evaluation["metrics"], "timings": report["timings"]}
    return det, report


def _normalizer(metrics: dict, fallback: float) -> float:
    """A camera's unit of score: its per-frame conformal threshold (a high nominal quantile)."""
    conformal = metrics["candidates"].get("conformal")
    return float(conformal["value"]) if conformal is not None else float(fallback)


def _combine_scores(reports: dict[str, dict], key: str, combination: str, normalizers: dict[str, float]) -> dict:
    """Every split's combined scores from the members' scores under `key`; `min_p` ranks each member's
    among its own calibration scores under the same key."""
    splits = reports[next(iter(reports))][key]
    calibration = {cam: r[key]["calibration"] for cam, r in reports.items()}
    return {split: None if splits[split] is None else combined_score(member_units(
                {cam: r[key][split] for cam, r in reports.items()}, combination, normalizers, calibration)
            ).astype(np.float32) for split in splits}


def _check_aligned(reports: dict[str, dict]) -> None:
    """Every camera's splits must hold the same frames in the same order, or the max over cameras is
    taken across different moments."""
    first_key, first = next(iter(reports.items()))
    for key, report in reports.items():
        if report["splits"] != first["splits"]:
            raise ValueError(f"cameras {first_key} and {key} got different episode splits")
        for split, frames in report["frame_sets"].items():
            ref = first["frame_sets"][split]
            if (frames is None) != (ref is None) or frames is not None and not (
                    np.array_equal(frames.episode_index, ref.episode_index)
                    and np.array_equal(frames.frame_index, ref.frame_index)):
                raise ValueError(f"{split} frames of {key} and {first_key} are not the same frames; record the "
                                 "cameras in the same datasets")


def train_multi_camera(cfg: TrainDetectorConfig) -> tuple[MultiCameraDetector, dict, dict[str, dict]]:
    """Trains one detector per `cfg.camera_keys` on the same splits and calibrates their combination.

    Returns the combined detector, its report (same layout as a single camera's) and each camera's report.
    """
    keys = list(dict.fromkeys(cfg.camera_keys or []))
    if cfg.combination not in COMBINATIONS:
        raise ValueError(f"--combination={cfg.combination}: choose one of {sorted(COMBINATIONS)}")
    if cfg.combination in RANKED_COMBINATIONS and cfg.threshold.calibration_fraction <= 0:
        raise ValueError(f"--combination={cfg.combination} ranks each member's scores among its held-out nominal "
                         "calibration scores: keep --threshold.calibration_fraction above 0")
    if len(keys) < 2:
        raise ValueError(f"camera_keys needs >= 2 distinct cameras for a multi-camera detector, got {keys}")
    motion_key = cfg.motion.camera_key
    if motion_key is not None and motion_key not in keys:
        raise ValueError(f"motion.camera_key {motion_key!r} must be one of camera_keys {keys}: the temporal member "
                         "uses that camera's backbone")
    sharpness_key = cfg.sharpness.camera_key
    if sharpness_key is not None and sharpness_key not in keys:
        raise ValueError(f"sharpness.camera_key {sharpness_key!r} must be one of camera_keys {keys}: the sharpness "
                         "member uses that camera's frames and episode splits")
    if cfg.motion.state_key is not None and not (cfg.motion.state_indices and cfg.motion.state_weight > 0):
        raise ValueError(f"--motion.state_key={cfg.motion.state_key} needs --motion.state_indices='[...]' (which "
                         f"of its values to condition on) and --motion.state_weight > 0, got "
                         f"{cfg.motion.state_indices} and {cfg.motion.state_weight}")
    members, reports = {}, {}
    for key in keys:
        log.info("training the detector of camera %s", key)
        members[key], reports[key] = train_detector(replace(cfg, camera_key=key, camera_keys=None))
    _check_aligned(reports)
    if motion_key is not None:
        log.info("training the temporal member of camera %s", motion_key)
        name = motion_member_name(motion_key)
        members[name], reports[name] = train_motion_member(cfg, members[motion_key], reports[motion_key])
    if sharpness_key is not None:
        log.info("fitting the sharpness member of camera %s", sharpness_key)
        name = sharpness_member_name(sharpness_key)
        members[name], reports[name] = train_sharpness_member(cfg, members[sharpness_key], reports[sharpness_key])
    first = reports[keys[0]]
    sets = first["frame_sets"]
    names = list(members)
    normalizers = {k: _normalizer(reports[k]["metrics"], members[k].threshold) for k in names}
    n, m = cfg.threshold.debounce_n, cfg.threshold.debounce_m
    calibration_scores = None if sets["calibration"] is None else {
        k: reports[k]["scores"]["calibration"] for k in names}
    det = MultiCameraDetector(members, normalizers, debounce_n=n, debounce_m=m, combination=cfg.combination,
                              calibration_scores=calibration_scores)
    scores = _combine_scores(reports, "scores", cfg.combination, normalizers)
    evaluation = evaluate_scores(det, scores, cfg.threshold, sets["calibration"], sets["val_fit"], sets["val_test"])
    report = {"splits": first["splits"], "test_source": first["test_source"], "val_test": sets["val_test"],
              "camera_key": " + ".join(names), "frame_hw": first["frame_hw"], "members": {
                  k: member_dirname(k) for k in names}, "normalizers": normalizers,
              "combination": cfg.combination, "score_unit": f"combined score ({COMBINATIONS[cfg.combination]})",
              "metrics": evaluation["metrics"], "scores": scores}
    if all("without_finetuning" in r for r in reports.values()):
        baseline_norm = {k: _normalizer(r["without_finetuning"], r["without_finetuning"]["threshold"]["value"])
                         for k, r in reports.items()}
        baseline = SimpleNamespace(threshold=math.nan, threshold_info={})
        report["without_finetuning"] = evaluate_scores(
            baseline, _combine_scores(reports, "without_finetuning_scores", cfg.combination, baseline_norm), cfg.threshold,
            sets["calibration"], sets["val_fit"], sets["val_test"])["metrics"]
    timed = {k: reports[k]["val_test"] if reports[k]["val_test"] is not None else reports[k]["frame_sets"]["calibration"]
             for k in keys}
    views = {k: frames.frames[:1] for k, frames in timed.items()}
    views.update({key: timed[keys[0]].states[:1] for key in det.state_keys})
    timings = {f"{member_dirname(k)}_train_s": reports[k]["timings"]["total_train_s"] for k in names}
    timings["total_train_s"] = sum(timings.values())
    timings["single_frame_fps"] = single_view_set_fps(det, views)
    report["timings"] = timings
    det.extra = {"metrics": evaluation["metrics"], "timings": timings}
    return det, report, reports
