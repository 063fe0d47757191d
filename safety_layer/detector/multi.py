"""One detector per camera, judged together: what a robot with a wrist and a scene camera needs.

A wrist camera sees what the gripper is about to touch (an occluded lens, blur, a lid on the bowl),
a fixed scene camera sees the table (a bowl taken away, flipped or moved while the wrist looks
elsewhere). Each camera keeps its own backbone, bank and statistics; its score is divided by its own
per-frame nominal quantile (its `conformal` threshold), so every camera speaks in the same units,
and the frames are anomalous iff the largest of those ratios reaches the combined threshold, which is
calibrated on the combined scores of the same held-out nominal episodes.
"""

import json
from pathlib import Path

import numpy as np
import torch

from safety_layer.detector.debounce import NofMDebounce
from safety_layer.detector.detector import CONFIG_FILE, MULTI_CAMERA_FILE, AnomalyDetector, operating_point

FORMAT_VERSION = 1


def combined_score(camera_scores: dict[str, np.ndarray]) -> np.ndarray:
    """The score the threshold applies to: the largest camera's, per frame."""
    return np.max(np.stack([np.asarray(s, dtype=np.float64) for s in camera_scores.values()]), axis=0)


def member_dirname(camera_key: str) -> str:
    return camera_key.rsplit(".", 1)[-1]


class MultiCameraDetector:
    """Per-camera `AnomalyDetector`s; anomalous iff max_c score_c / normalizer_c >= threshold."""

    def __init__(self, members: dict[str, AnomalyDetector], normalizers: dict[str, float], threshold: float = 1.0,
                 threshold_info: dict | None = None, debounce_n: int = 2, debounce_m: int = 3, extra: dict | None = None):
        if len(members) < 2:
            raise ValueError(f"a multi-camera detector needs >= 2 cameras, got {sorted(members)}")
        for key, det in members.items():
            if det.camera_key != key:
                raise ValueError(f"the detector given for camera {key!r} was trained on {det.camera_key!r}")
        if set(normalizers) != set(members):
            raise ValueError(f"normalizers for {sorted(normalizers)} but cameras {sorted(members)}")
        bad = {k: v for k, v in normalizers.items() if not (np.isfinite(v) and v > 0)}
        if bad:
            raise ValueError(f"camera score normalizers must be finite and > 0, got {bad}")
        NofMDebounce(debounce_n, debounce_m)  # validates n, m
        self.members, self.normalizers = dict(members), {k: float(v) for k, v in normalizers.items()}
        self.threshold, self.threshold_info = float(threshold), threshold_info or {}
        self.debounce_n, self.debounce_m = debounce_n, debounce_m
        self.extra = extra or {}

    @property
    def camera_keys(self) -> tuple[str, ...]:
        return tuple(self.members)

    def score_views(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """{camera key: score / normalizer} for a dict of each camera's uint8 (B, H, W, 3) frames."""
        missing = [k for k in self.members if k not in views]
        if missing:
            raise KeyError(f"no frames of camera(s) {missing} (got {sorted(views)})")
        return {k: det.score(views[k]) / np.float32(self.normalizers[k]) for k, det in self.members.items()}

    def score(self, views: dict[str, np.ndarray]) -> np.ndarray:
        """Combined scores (B,): the largest camera's normalised score."""
        return combined_score(self.score_views(views)).astype(np.float32)

    def is_anomalous(self, views: dict[str, np.ndarray]) -> np.ndarray:
        return self.score(views) >= self.threshold

    def use_threshold(self, method: str | float) -> None:
        """A stored operating point of the combined score ("conformal", "max_f1", ...) or a given value."""
        self.threshold, self.threshold_info = operating_point(self.threshold_info, method)

    def make_debouncer(self) -> NofMDebounce:
        return NofMDebounce(self.debounce_n, self.debounce_m)

    def save_pretrained(self, directory: str | Path) -> Path:
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        for key, det in self.members.items():
            det.save_pretrained(directory / member_dirname(key))
        config = {"format_version": FORMAT_VERSION,
                  "members": {key: member_dirname(key) for key in self.members},
                  "normalizers": self.normalizers, "threshold": self.threshold,
                  "threshold_info": self.threshold_info,
                  "debounce": {"n": self.debounce_n, "m": self.debounce_m}, **self.extra}
        (directory / MULTI_CAMERA_FILE).write_text(json.dumps(config, indent=2, default=float))
        return directory

    @classmethod
    def from_pretrained(cls, directory: str | Path, *, device: str | torch.device = "cpu") -> "MultiCameraDetector":
        directory = Path(directory)
        path = directory / MULTI_CAMERA_FILE
        if not path.is_file():
            raise FileNotFoundError(f"{directory} is not a multi-camera detector directory (no {MULTI_CAMERA_FILE})")
        cfg = json.loads(path.read_text())
        members = {}
        for key, subdir in cfg["members"].items():
            if not (directory / subdir / CONFIG_FILE).is_file():
                raise FileNotFoundError(f"{path} lists camera {key!r} in {directory / subdir}, which holds no detector")
            members[key] = AnomalyDetector.from_pretrained(directory / subdir, camera_key=key, device=device)
        known = {"format_version", "members", "normalizers", "threshold", "threshold_info", "debounce"}
        return cls(members, cfg["normalizers"], cfg["threshold"], cfg["threshold_info"], cfg["debounce"]["n"],
                   cfg["debounce"]["m"], extra={k: v for k, v in cfg.items() if k not in known})


def load_detector(directory: str | Path, *, device: str | torch.device = "cpu"):
    """An `AnomalyDetector` or a `MultiCameraDetector`, whichever `directory` holds."""
    if (Path(directory) / MULTI_CAMERA_FILE).is_file():
        return MultiCameraDetector.from_pretrained(directory, device=device)
    return AnomalyDetector.from_pretrained(directory, device=device)
