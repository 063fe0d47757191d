"""One detector per camera, judged together: what a robot with a wrist and a scene camera needs.

A wrist camera sees what the gripper is about to touch (an occluded lens, blur, a lid on the bowl),
a fixed scene camera sees the table (a bowl taken away, flipped or moved while the wrist looks
elsewhere), and a temporal member on the fixed camera sees a bowl that is being shaken or pushed.
Each member keeps its own backbone, bank and statistics. Its score is put in units shared by all
members, and the frames are anomalous iff the largest member's reaches the combined threshold, which is
calibrated on the combined scores of the same held-out nominal episodes. Two ways to share units
(`combination`, docs/decisions/0004-rank-ratio-combination.md):

- `max_ratio`: a member's score divided by its own per-frame nominal quantile (its `conformal`
  threshold), so the members agree at that one quantile;
- `rank_ratio`: below the member's normalizer, -log10 of its conformal p-value (its score ranked among
  its own scores of the held-out nominal frames) rescaled to [0, 1); from the normalizer on,
  `max_ratio`'s ratio. The members agree over their nominal bulk, as ranks make them, and scores beyond
  the calibration range keep their order instead of tying; every threshold >= 1 (the conformal ones)
  makes the same decisions as `max_ratio`.

A sharpness member (`safety_layer.detector.sharpness`) on the wrist camera sees the blur the frame
members' features are trained to ignore.

Members are named: a frame detector by its camera key, a temporal one by `motion_member_name(camera)`, a
sharpness one by `sharpness_member_name(camera)`.
"""

import json
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import save_file

from safety_layer.detector.artifact import (
    CONFIG_FILE,
    FORMAT_VERSION,
    MULTI_CAMERA_FILE,
    check_calibration_scores,
    check_debounce,
    check_normalizers,
    check_operating_points,
    fail,
    field,
    load_tensors,
    member_directory,
    naming,
    read_json,
)
from safety_layer.detector.debounce import NofMDebounce
from safety_layer.detector.detector import AnomalyDetector, DetectorMember
from safety_layer.detector.motion import MotionDetector
from safety_layer.detector.scorer import AnomalyScorer, CalibratedScorer
from safety_layer.detector.sharpness import SharpnessDetector

DETECTOR_KINDS = {cls.kind: cls for cls in (AnomalyDetector, MotionDetector, SharpnessDetector)}
# A member's name: its camera key, with the suffix of its kind for members that are not frame detectors.
MEMBER_SUFFIXES = {MotionDetector.kind: "_motion", SharpnessDetector.kind: "_sharpness"}
CALIBRATION_SCORES_FILE = "calibration_scores.safetensors"
COMBINATIONS = {"max_ratio": "max over members of score / member normalizer",
                "rank_ratio": "max over members of the conformal rank below the member normalizer (in [0, 1)), "
                              "score / member normalizer from it on"}
# Combinations that rank a member's scores among its held-out nominal calibration scores.
RANKED_COMBINATIONS = ("rank_ratio",)


def combined_score(member_scores: dict[str, np.ndarray]) -> np.ndarray:
    """The score the threshold applies to: the largest member's, per frame."""
    return np.max(np.stack([np.asarray(s, dtype=np.float64) for s in member_scores.values()]), axis=0)


def conformal_p_values(scores: np.ndarray, calibration: np.ndarray) -> np.ndarray:
    """(1 + #calibration scores >= s) / (n + 1) for each s: the conformal p-value of a nominal score
    among n exchangeable nominal calibration scores."""
    ranked = np.sort(np.asarray(calibration, dtype=np.float64))
    at_least = len(ranked) - np.searchsorted(ranked, np.asarray(scores, dtype=np.float64), side="left")
    return (1.0 + at_least) / (len(ranked) + 1.0)


def _nan_kept(scores, units: np.ndarray) -> np.ndarray:
    """`units`, NaN where `scores` is: a rank would count a NaN score as above every calibration score."""
    return np.where(np.isnan(np.asarray(scores, dtype=np.float64)), np.nan, units)


def _rank_at_unit(normalizer: float, calibration: np.ndarray) -> float:
    """-log10 of the normalizer's own conformal p-value among `calibration`, which `rank_ratio` divides
    ranks by; > 0, or a clear error."""
    at_unit = -np.log10(conformal_p_values(np.array([normalizer]), calibration))[0]
    if at_unit <= 0:
        raise ValueError(f"normalizer {normalizer:.4g} lies at or below every calibration score, so no rank "
                         "reaches it: a member's normalizer must be a quantile of its calibration scores")
    return at_unit


def rank_ratio_units(scores, normalizer: float, calibration: np.ndarray) -> np.ndarray:
    """`rank_ratio` units of one member's scores (float64): score / normalizer from the normalizer on;
    below it -log10 of the conformal p-value among `calibration`, divided by that of the normalizer
    itself, so the units rise monotonically through 1 where the two meet. NaN stays NaN."""
    scores = np.asarray(scores, dtype=np.float64)
    at_unit = _rank_at_unit(normalizer, calibration)
    below = np.minimum(-np.log10(conformal_p_values(scores, calibration)) / at_unit, np.nextafter(1.0, 0.0))
    ratio = scores / normalizer
    return _nan_kept(scores, np.where(ratio >= 1.0, ratio, below))


def member_units(raw_scores: dict[str, np.ndarray], combination: str, normalizers: dict[str, float],
                 calibration_scores: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Each member's raw score in the units its combination shares (float64): score / normalizer for
    `max_ratio`, -log10 of its conformal p-value among its calibration scores joined to that ratio at
    the normalizer for `rank_ratio`. NaN scores stay NaN, so a frame no member can judge is not counted
    as nominal."""
    if combination == "max_ratio":
        return {name: np.asarray(s, dtype=np.float64) / normalizers[name] for name, s in raw_scores.items()}
    if combination == "rank_ratio":
        return {name: rank_ratio_units(s, normalizers[name], calibration_scores[name]) for name, s in raw_scores.items()}
    raise ValueError(f"unknown combination {combination!r}; choose one of {sorted(COMBINATIONS)}")


def score_episodes(det: AnomalyScorer, frames: dict) -> dict[str, np.ndarray]:
    """{member: scores} of whole recorded episodes, scored one episode at a time and in order (a temporal
    member keeps history within an episode) through `score_views`, as the safety layer scores them.
    `frames`: {camera key: FrameSet} of the same frames, whose states a state-conditioned member gets."""
    first = next(iter(frames.values()))
    state_keys = det.state_keys
    if state_keys and first.states is None:
        raise ValueError(f"the detector judges frames with {list(state_keys)}, which the frames' dataset does not hold")
    out: dict[str, np.ndarray] = {}
    for episode in np.unique(first.episode_index):
        det.reset()
        in_episode = first.episode_index == episode
        views = {k: f.frames[in_episode] for k, f in frames.items()}
        views.update({key: first.states[in_episode] for key in state_keys})
        for name, scores in det.score_views(views).items():
            out.setdefault(name, np.empty(len(first.episode_index)))[in_episode] = scores  # in the frames' own order
    return out


def motion_member_name(camera_key: str) -> str:
    return camera_key + MEMBER_SUFFIXES[MotionDetector.kind]


def sharpness_member_name(camera_key: str) -> str:
    return camera_key + MEMBER_SUFFIXES[SharpnessDetector.kind]


def member_dirname(name: str) -> str:
    return name.rsplit(".", 1)[-1]


def member_name(det: DetectorMember) -> str:
    """The name a member goes by: its camera key, or for a temporal or sharpness member `motion_member_name`
    or `sharpness_member_name` of it."""
    return det.camera_key + MEMBER_SUFFIXES.get(det.kind, "")


class MultiCameraDetector(CalibratedScorer):
    """Named `DetectorMember`s (per camera, temporal, sharpness); anomalous iff the largest member's score,
    in the units `combination` gives them, reaches the threshold. `rank_ratio` needs each member's scores
    of the held-out nominal calibration frames (`calibration_scores`); with `max_ratio` they are optional
    (the trainer stores them either way)."""

    def __init__(self, members: dict[str, DetectorMember], normalizers: dict[str, float], threshold: float = 1.0,
                 threshold_info: dict | None = None, debounce_n: int = 2, debounce_m: int = 3, extra: dict | None = None,
                 combination: str = "max_ratio", calibration_scores: dict[str, np.ndarray] | None = None):
        if len(members) < 2:
            raise ValueError(f"a multi-camera detector needs >= 2 members, got {sorted(members)}")
        for name, det in members.items():
            if member_name(det) != name:
                raise ValueError(f"member {name!r} is a {det.kind} detector of camera "
                                 f"{det.camera_key!r}, so its name must be {member_name(det)!r}")
        if set(normalizers) != set(members):
            raise ValueError(f"normalizers for {sorted(normalizers)} but members {sorted(members)}")
        bad = {k: v for k, v in normalizers.items() if not (np.isfinite(v) and v > 0)}
        if bad:
            raise ValueError(f"camera score normalizers must be finite and > 0, got {bad}")
        NofMDebounce(debounce_n, debounce_m)  # validates n, m
        if combination not in COMBINATIONS:
            raise ValueError(f"unknown combination {combination!r}; choose one of {sorted(COMBINATIONS)}")
        if combination in RANKED_COMBINATIONS or calibration_scores is not None:
            calibration_scores = _checked_calibration_scores(calibration_scores, members, combination)
        if combination == "rank_ratio":
            for name, calibration in calibration_scores.items():  # a normalizer no rank reaches raises here
                _rank_at_unit(normalizers[name], calibration)
        self.combination, self.calibration_scores = combination, calibration_scores
        self.members, self.normalizers = dict(members), {k: float(v) for k, v in normalizers.items()}
        self.threshold, self.threshold_info = float(threshold), threshold_info or {}
        self.debounce_n, self.debounce_m = debounce_n, debounce_m
        self.extra = extra or {}

    @property
    def camera_keys(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(det.camera_key for det in self.members.values()))

    @property
    def state_keys(self) -> tuple[str, ...]:
        """Non-image observation keys some member needs in the views (a state-conditioned temporal one)."""
        return tuple(dict.fromkeys(k for det in self.members.values() for k in det.state_keys))

    @property
    def history_keys(self) -> tuple[str, ...]:
        """The views the temporal members keep a history of (`observe`)."""
        return tuple(dict.fromkeys(k for det in self.members.values() for k in det.history_keys))

    def score_views(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """{member name: score in the combination's units} for a dict of each camera's uint8 (B, H, W, 3)
        frames (and, for a state-conditioned member, each `state_keys` entry's (B, S) values)."""
        missing = [k for k in self.camera_keys if k not in views]
        if missing:
            raise KeyError(f"no frames of camera(s) {missing} (got {sorted(views)})")
        raw = {name: det.score_views(views)[det.camera_key] for name, det in self.members.items()}
        return {name: s.astype(np.float32) for name, s in
                member_units(raw, self.combination, self.normalizers, self.calibration_scores).items()}

    def anomaly_maps(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Each localising member's map of its camera (`AnomalyDetector.anomaly_map`); the temporal and
        sharpness members localise nothing."""
        maps: dict[str, np.ndarray] = {}
        for det in self.members.values():
            if det.camera_key not in views:  # a camera the caller did not ask to map
                continue
            for key, heat in det.anomaly_maps(views).items():
                maps[key] = heat if key not in maps else np.maximum(maps[key], heat)
        return maps

    def reset(self) -> None:
        """Starts a new episode: temporal members forget their history."""
        for det in self.members.values():
            det.reset()

    def observe(self, views: dict[str, np.ndarray]) -> None:
        """Frames that are not scored still reach the temporal members, so their history has no gaps."""
        for det in self.members.values():
            det.observe(views)

    def score(self, views: dict[str, np.ndarray]) -> np.ndarray:
        """Combined scores (B,): the largest member's normalised score."""
        return combined_score(self.score_views(views)).astype(np.float32)

    def is_anomalous(self, views: dict[str, np.ndarray]) -> np.ndarray:
        return self.score(views) >= self.threshold

    def save_pretrained(self, directory: str | Path) -> Path:
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        for key, det in self.members.items():
            det.save_pretrained(directory / member_dirname(key))
        if self.calibration_scores is not None:
            save_file({name: np.sort(np.asarray(s, dtype=np.float64)) for name, s in self.calibration_scores.items()},
                      str(directory / CALIBRATION_SCORES_FILE))
        config = {"format_version": FORMAT_VERSION,
                  "members": {key: member_dirname(key) for key in self.members},
                  "combination": self.combination, "normalizers": self.normalizers, "threshold": self.threshold,
                  "threshold_info": self.threshold_info,
                  "debounce": {"n": self.debounce_n, "m": self.debounce_m}, **self.extra}
        (directory / MULTI_CAMERA_FILE).write_text(json.dumps(config, indent=2, default=float))
        return directory

    @classmethod
    def from_pretrained(cls, directory: str | Path, *, device: str | torch.device = "cpu") -> "MultiCameraDetector":
        """Loads a saved detector, its files checked first (`artifact`): members only from inside
        `directory`, finite and positive normalizers and thresholds, finite calibration scores."""
        directory = Path(directory)
        path = directory / MULTI_CAMERA_FILE
        if not path.is_file():
            raise FileNotFoundError(f"{directory} is not a multi-camera detector directory (no {MULTI_CAMERA_FILE})")
        cfg = read_json(path, "the multi-camera detector's config")
        listed = field(path, cfg, "members")
        if not isinstance(listed, dict) or len(listed) < 2:
            raise fail(path, "members", f"is {listed!r}, not an object naming >= 2 member directories")
        subdirs = {name: member_directory(path, directory, name, subdir) for name, subdir in listed.items()}
        combination = cfg.get("combination", "max_ratio")  # artifacts written before combinations were selectable
        if combination not in COMBINATIONS:
            raise ValueError(f"{path} combines its members by {combination!r}, which this version does not have "
                             f"(it has {sorted(COMBINATIONS)}; min_p was removed, docs/decisions/0011-removed-options.md): "
                             "retrain the detector")
        normalizers = check_normalizers(path, field(path, cfg, "normalizers"), listed)
        check_operating_points(path, cfg, positive=True)  # combined scores are ratios and ranks, >= 0
        n, m = check_debounce(path, cfg)
        calibration = directory / CALIBRATION_SCORES_FILE
        if combination in RANKED_COMBINATIONS and not calibration.is_file():
            raise FileNotFoundError(f"{path} combines its members by {combination}, which needs their calibration scores in "
                                    f"{calibration}; that file is missing: copy the whole detector directory")
        calibration_scores = None
        if calibration.is_file():
            calibration_scores = load_tensors(calibration, "the members' calibration scores", framework="numpy")
            check_calibration_scores(calibration, calibration_scores, listed)
        # A member's own threshold does not decide here (the normalizers and this threshold do).
        members = {name: _load_member(subdir, device, as_member=True) for name, subdir in subdirs.items()}
        known = {"format_version", "members", "combination", "normalizers", "threshold", "threshold_info", "debounce"}
        with naming(path):
            return cls(members, normalizers, cfg["threshold"], cfg["threshold_info"], n, m,
                       extra={k: v for k, v in cfg.items() if k not in known}, combination=combination,
                       calibration_scores=calibration_scores)


def _checked_calibration_scores(calibration_scores: dict | None, members: dict, combination: str) -> dict[str, np.ndarray]:
    """Each member's calibration scores as a finite, non-empty float64 array, or a clear error."""
    calibration_scores = calibration_scores or {}
    if set(calibration_scores) != set(members):
        raise ValueError(f"combination {combination} needs every member's calibration scores: got them for "
                         f"{sorted(calibration_scores)}, members are {sorted(members)}")
    checked = {name: np.asarray(s, dtype=np.float64).ravel() for name, s in calibration_scores.items()}
    bad = [name for name, s in checked.items() if s.size == 0 or not np.isfinite(s).all()]
    if bad:
        raise ValueError(f"calibration scores of {bad} are empty or hold NaN / inf")
    return checked


def _load_member(directory: Path, device, as_member: bool = False) -> DetectorMember:
    """The detector of whichever kind `directory`'s config names."""
    config = directory / CONFIG_FILE
    if not config.is_file():
        return AnomalyDetector.from_pretrained(directory, device=device)  # raises its clear error
    kind = read_json(config, "the detector's config").get("kind", AnomalyDetector.kind)
    if kind not in DETECTOR_KINDS:
        raise ValueError(f"{config} holds a {kind!r} detector; known kinds: {sorted(DETECTOR_KINDS)}")
    return DETECTOR_KINDS[kind].from_pretrained(directory, device=device, as_member=as_member)


def load_detector(directory: str | Path, *, device: str | torch.device = "cpu") -> DetectorMember | MultiCameraDetector:
    """A `DetectorMember` (of any kind) or a `MultiCameraDetector`, whichever `directory` holds."""
    if (Path(directory) / MULTI_CAMERA_FILE).is_file():
        return MultiCameraDetector.from_pretrained(directory, device=device)
    return _load_member(Path(directory), device)
