"""A camera-health member: how much fine detail a frame holds, against nominal frames.

The frame members cannot be trusted with blur. DINO self-distillation trains them to give the same
features to views that differ by its augmentations, and a blurred view is one of them, so their features
are made blind to the smeared or defocused lens a detector should notice (blur is the type the bowl
scene's detectors missed most). A classic focus measure sees it directly. `SharpnessDetector` takes the
mean squared difference between neighbouring grey levels in four directions (horizontal, vertical, both
diagonals) at full and half resolution, on a log scale. Each is z-scored with nominal frames' statistics,
and the score is the largest shortfall: how many nominal standard deviations the frame lacks in its least
detailed direction (motion blur smears along one). It is one-sided: a frame with more detail than the
nominal ones is left to the other members. There is nothing to train, so it takes seconds to fit.
"""

import json
from pathlib import Path

import numpy as np
from safetensors.numpy import save_file

from safety_layer.detector.artifact import (
    CONFIG_FILE,
    FORMAT_VERSION,
    RESTORE,
    check_debounce,
    check_operating_points,
    fail,
    finite_array,
    load_tensors,
    naming,
    read_json,
)
from safety_layer.detector.debounce import NofMDebounce
from safety_layer.detector.detector import DetectorMember
from safety_layer.detector.preprocess import crop_roi, validate_frames, validate_roi

STATISTICS_FILE = "statistics.safetensors"
SCALES = (1, 2)
DIRECTIONS = ("horizontal", "vertical", "diagonal", "antidiagonal")
# The log of a uniform frame's zero energy would be -inf; 1e-10 lies far below one grey level's step.
ENERGY_FLOOR = 1e-10
STD_FLOOR = 1e-6
CHUNK = 256


def detail_energies(frames: np.ndarray, roi: tuple[float, float, float, float] | None = None) -> np.ndarray:
    """log mean squared neighbour difference of the grey levels (in [0, 1]) per direction and scale,
    float64 (B, len(SCALES) * len(DIRECTIONS)), for uint8 (B, H, W, 3) frames."""
    out = []
    for start in range(0, len(frames), CHUNK):
        grey = crop_roi(frames[start : start + CHUNK], roi).astype(np.float32).mean(-1) / 255.0
        columns = []
        for scale in SCALES:
            h, w = (grey.shape[1] // scale) * scale, (grey.shape[2] // scale) * scale
            g = grey[:, :h, :w].reshape(len(grey), h // scale, scale, w // scale, scale).mean((2, 4))
            for d in (g[:, :, 1:] - g[:, :, :-1], g[:, 1:] - g[:, :-1],
                      g[:, 1:, 1:] - g[:, :-1, :-1], g[:, 1:, :-1] - g[:, :-1, 1:]):
                columns.append(np.log(np.square(d, dtype=np.float64).mean((1, 2)) + ENERGY_FLOOR))
        out.append(np.stack(columns, axis=1))
    return np.concatenate(out)


class SharpnessDetector(DetectorMember):
    """Scores frames by how far their least detailed direction falls below nominal frames' detail, in
    nominal standard deviations; anomalous iff score >= threshold."""

    kind = "sharpness"

    def __init__(self, mean: np.ndarray, std: np.ndarray, *, camera_key: str, frame_hw: tuple[int, int],
                 roi=None, threshold: float = float("inf"), threshold_info: dict | None = None,
                 debounce_n: int = 2, debounce_m: int = 3, extra: dict | None = None):
        n_features = len(SCALES) * len(DIRECTIONS)
        mean, std = np.asarray(mean, np.float64), np.asarray(std, np.float64)
        if mean.shape != (n_features,) or std.shape != (n_features,):
            raise ValueError(f"a sharpness member's statistics are {n_features} means and stds (directions "
                             f"{DIRECTIONS} at scales {SCALES}), got shapes {mean.shape} and {std.shape}")
        if not (np.isfinite(mean).all() and np.isfinite(std).all() and (std > 0).all()):
            raise ValueError("a sharpness member's statistics must be finite, with stds > 0")
        NofMDebounce(debounce_n, debounce_m)  # validates n, m
        self.mean, self.std = mean, std
        self.camera_key, self.frame_hw, self.roi = camera_key, tuple(frame_hw), validate_roi(roi)
        self.threshold, self.threshold_info = float(threshold), threshold_info or {}
        self.debounce_n, self.debounce_m = debounce_n, debounce_m
        self.extra = extra or {}

    @classmethod
    def fit(cls, frames: np.ndarray, **kwargs) -> "SharpnessDetector":
        """The statistics of nominal uint8 (B, H, W, 3) frames (at least 2)."""
        frames = validate_frames(frames, kwargs.get("frame_hw"))
        if len(frames) < 2:
            raise ValueError(f"a sharpness member needs >= 2 nominal frames to fit its statistics, got {len(frames)}")
        energies = detail_energies(frames, validate_roi(kwargs.get("roi")))
        return cls(energies.mean(0), np.maximum(energies.std(0), STD_FLOOR), **kwargs)

    @property
    def feature_dim(self) -> int:
        return len(self.mean)

    def score(self, frames: np.ndarray) -> np.ndarray:
        """Largest shortfall of detail below the nominal mean, in nominal stds, float32 (B,)."""
        energies = detail_energies(validate_frames(frames, self.frame_hw), self.roi)
        return ((self.mean - energies) / self.std).max(axis=1).astype(np.float32)

    def config_dict(self) -> dict:
        return {"format_version": FORMAT_VERSION, "kind": self.kind, "camera_key": self.camera_key,
                "frame_hw": list(self.frame_hw), "roi": None if self.roi is None else list(self.roi),
                "scales": list(SCALES), "directions": list(DIRECTIONS), "threshold": self.threshold,
                "threshold_info": self.threshold_info, "debounce": {"n": self.debounce_n, "m": self.debounce_m},
                **self.extra}

    def save_pretrained(self, directory: str | Path) -> Path:
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        save_file({"mean": self.mean, "std": self.std}, str(directory / STATISTICS_FILE))
        (directory / CONFIG_FILE).write_text(json.dumps(self.config_dict(), indent=2, default=float))
        return directory

    @classmethod
    def from_pretrained(cls, directory: str | Path, *, as_member: bool = False, **_device) -> "SharpnessDetector":
        """Loads a saved member, its files checked first (`artifact`; its threshold only when it decides, not
        `as_member` of a `MultiCameraDetector`); it runs on numpy: a `device` argument is accepted and ignored."""
        directory = Path(directory)
        config_path = directory / CONFIG_FILE
        if not config_path.is_file():
            raise FileNotFoundError(f"{directory} is not a detector directory (no {CONFIG_FILE})")
        cfg = read_json(config_path, "the detector's config")
        if cfg.get("kind") != cls.kind:
            raise ValueError(f"{directory} holds a {cfg.get('kind', 'frame')!r} detector, not a {cls.kind!r} one: "
                             "load it with safety_layer.detector.load_detector(path)")
        if cfg.get("scales") != list(SCALES) or cfg.get("directions") != list(DIRECTIONS):
            raise ValueError(f"{config_path} measures detail at scales {cfg.get('scales')} in directions "
                             f"{cfg.get('directions')}; this version measures {list(SCALES)} and {list(DIRECTIONS)}")
        # A shortfall of detail is negative on frames more detailed than the nominal mean: any finite level.
        if not as_member:
            check_operating_points(config_path, cfg, positive=False)
        n, m = check_debounce(config_path, cfg)
        statistics_path = directory / STATISTICS_FILE
        stats = load_tensors(statistics_path, "the nominal detail statistics", framework="numpy")
        n_features = len(SCALES) * len(DIRECTIONS)
        for name in ("mean", "std"):
            if name not in stats:
                raise fail(statistics_path, name, "is missing", RESTORE)
            finite_array(statistics_path, name, stats[name], (n_features,), non_negative=name == "std")
        if (stats["std"] <= 0).any():
            raise fail(statistics_path, "std", "holds a zero standard deviation, which no shortfall can be measured in",
                       RESTORE)
        known = {"format_version", "kind", "camera_key", "frame_hw", "roi", "scales", "directions", "threshold",
                 "threshold_info", "debounce"}
        with naming(config_path):
            return cls(stats["mean"], stats["std"], camera_key=cfg["camera_key"], frame_hw=tuple(cfg["frame_hw"]),
                       roi=cfg.get("roi"), threshold=cfg["threshold"], threshold_info=cfg["threshold_info"],
                       debounce_n=n, debounce_m=m, extra={k: v for k, v in cfg.items() if k not in known})
