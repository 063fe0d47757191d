"""The configuration of `safety-train-detector`: the datasets, the members' recipes and the threshold's.

`check_ranges` checks the counts, rates and choices before any dataset is read, each error naming its
flag (the CLI runs it on the parsed configuration).
"""

import math
from dataclasses import dataclass, field

from safety_layer.detector.backbone import FEATURE_DIMS, FEATURE_LAYERS, INITS
from safety_layer.detector.bank import INDEX_TYPES
from safety_layer.detector.data import VIDEO_BACKEND
from safety_layer.detector.dino import DinoConfig
from safety_layer.detector.patch_bank import SAMPLINGS

THRESHOLD_METHODS = ("auto", "conformal", "conformal_rollout", "start", "max_f1")


@dataclass
class DatasetSpec:
    repo_id: str | None = None
    root: str | None = None
    episodes: list[int] | None = None
    video_backend: str = VIDEO_BACKEND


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
class PatchBankConfig:
    """The frame members' bank of nominal patch features, for anomaly maps only: the score never reads it
    (docs/decisions/0027-anomaly-maps.md)."""

    enabled: bool = True
    max_frames: int = 400  # evenly spaced bank frames whose patches are drawn from
    size: int = 16384  # patches kept
    sampling: str = "random"  # random | coreset (k-center greedy, slower)
    quantile: float = 0.99  # of held-out nominal patches' distances: the maps' unit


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
    # the other members' rate of 0.01 its nominal tail raised the combined threshold and cost them recall
    # (ACT's build: rollout TPR 0.844 at TNR 0.917 against 0.875 at 0.938 at 0.001,
    # docs/decisions/0002-detector-members.md). Needs >= 999 calibration frames at 0.001.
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
    # by its own per-frame nominal quantile (threshold.false_alarm_rate); `rank_ratio` ranks each among its
    # own calibration scores below that quantile and divides from it on, which puts the members in the
    # same units over their nominal bulk (cpu-small's choice, docs/decisions/0004-rank-ratio-combination.md).
    combination: str = "max_ratio"
    output_dir: str = "outputs/detector"
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    dino: DinoConfig = field(default_factory=DinoConfig)
    bank: BankConfig = field(default_factory=BankConfig)
    patch_bank: PatchBankConfig = field(default_factory=PatchBankConfig)
    threshold: ThresholdConfig = field(default_factory=ThresholdConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    sharpness: SharpnessConfig = field(default_factory=SharpnessConfig)
    # Also evaluate the same backbone without DINO fine-tuning, to measure what fine-tuning buys.
    compare_without_finetuning: bool = True
    device: str = "auto"
    seed: int = 0
    num_threads: int | None = None
    # Frame members (one per camera) trained side by side, each in a worker process of its own on
    # `num_threads` threads; the same members as trained one after another (docs/decisions/0031-camera-workers.md).
    camera_workers: int = 1
    batch_size: int = 64
    progress: bool = True


def _count(minimum: int, optional: bool = False):
    def ok(value) -> bool:
        return (optional and value is None) or (isinstance(value, int) and not isinstance(value, bool)
                                                 and value >= minimum)
    return ok, f"an integer >= {minimum}" + (" (or null)" if optional else "")


def _rate(optional: bool = False, zero: bool = False):
    """A fraction in (0, 1), or [0, 1) with `zero`."""
    def ok(value) -> bool:
        if optional and value is None:
            return True
        return (isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
                and (value >= 0 if zero else value > 0) and value < 1)
    return ok, ("a fraction in [0, 1)" if zero else "a fraction in (0, 1)") + (" (or null)" if optional else "")


def _positive():
    return (lambda value: isinstance(value, int | float) and math.isfinite(value) and value > 0), "a number > 0"


def _probability():
    return (lambda value: isinstance(value, int | float) and 0 <= value <= 1), "a probability in [0, 1]"


def _one_of(choices):
    return (lambda value: value in choices), f"one of {list(choices)}"


def check_ranges(cfg: "TrainDetectorConfig") -> None:
    """Every count, rate and choice of `cfg` in range, or a ValueError naming its flag."""
    b, d, k, t, mo = cfg.backbone, cfg.dino, cfg.bank, cfg.threshold, cfg.motion
    rules = {
        "batch_size": (cfg.batch_size, _count(1)), "num_threads": (cfg.num_threads, _count(1, optional=True)),
        "camera_workers": (cfg.camera_workers, _count(1)),
        "backbone.arch": (b.arch, _one_of(sorted(FEATURE_DIMS))), "backbone.init": (b.init, _one_of(INITS)),
        "backbone.feature_layer": (b.feature_layer, _one_of(FEATURE_LAYERS)),
        "backbone.image_size": (b.image_size, _count(1)),
        "dino.epochs": (d.epochs, _count(1)), "dino.batch_size": (d.batch_size, _count(1)),
        "dino.lr": (d.lr, _positive()), "dino.n_local_views": (d.n_local_views, _count(0)),
        "dino.max_frames": (d.max_frames, _count(1, optional=True)), "dino.num_workers": (d.num_workers, _count(0)),
        "dino.solarization_prob": (d.solarization_prob, _probability()), "dino.cj_prob": (d.cj_prob, _probability()),
        "dino.random_gray_scale": (d.random_gray_scale, _probability()),
        **{f"dino.gaussian_blur[{i}]": (p, _probability()) for i, p in enumerate(d.gaussian_blur)},
        "bank.index": (k.index, _one_of(INDEX_TYPES)), "bank.k": (k.k, _count(1)),
        "bank.frame_stride": (k.frame_stride, _count(1)), "bank.coreset_size": (k.coreset_size, _count(1, True)),
        "bank.ivf_nlist": (k.ivf_nlist, _count(1, optional=True)), "bank.ivf_nprobe": (k.ivf_nprobe, _count(1)),
        "bank.hnsw_m": (k.hnsw_m, _count(1)),
        "patch_bank.max_frames": (cfg.patch_bank.max_frames, _count(1)),
        "patch_bank.size": (cfg.patch_bank.size, _count(1)),
        "patch_bank.sampling": (cfg.patch_bank.sampling, _one_of(SAMPLINGS)),
        "patch_bank.quantile": (cfg.patch_bank.quantile, _rate()),
        "threshold.method": (t.method, _one_of(THRESHOLD_METHODS)),
        "threshold.false_alarm_rate": (t.false_alarm_rate, _rate()),
        "threshold.rollout_false_alarm_rate": (t.rollout_false_alarm_rate, _rate(optional=True)),
        "threshold.start_false_alarm_rate": (t.start_false_alarm_rate, _rate(optional=True)),
        "threshold.calibration_fraction": (t.calibration_fraction, _rate(zero=True)),
        "threshold.val_fit_fraction": (t.val_fit_fraction, _rate()),
        "threshold.debounce_n": (t.debounce_n, _count(1)), "threshold.debounce_m": (t.debounce_m, _count(1)),
        "motion.lag": (mo.lag, _count(1)), "motion.state_weight": (mo.state_weight, _positive()),
        **{f"motion.state_indices[{i}]": (index, _count(0)) for i, index in enumerate(mo.state_indices)},
        "sharpness.false_alarm_rate": (cfg.sharpness.false_alarm_rate, _rate()),
        **{f"{name}.episodes[{i}]": (episode, _count(0))
           for name, spec in (("dataset", cfg.dataset), ("val", cfg.val), ("test", cfg.test),
                              ("rollouts", cfg.rollouts))
           for i, episode in enumerate(spec.episodes or [])},
    }
    for flag, (value, (ok, rule)) in rules.items():
        if not ok(value):
            raise ValueError(f"--{flag}={value!r}: must be {rule}")
    if t.debounce_n > t.debounce_m:
        raise ValueError(f"--threshold.debounce_n={t.debounce_n} > --threshold.debounce_m={t.debounce_m}: an alarm "
                         "needs n of the last m frames, so n must be <= m")
