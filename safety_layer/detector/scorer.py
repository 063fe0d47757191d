"""AnomalyScorer: the one detector interface the safety layer calls.

A single-camera member (`DetectorMember`), a multi-member ensemble (`MultiCameraDetector`) and a
detector scoring in a worker process (`DetectorProcess`) all implement it, so the layer never probes a
detector for optional attributes (docs/decisions/0003-one-detector-interface.md). The two in-process
kinds share `CalibratedScorer`: the operating points stored with the artifact and the debounce window.
"""

from abc import ABC, abstractmethod

import numpy as np

from safety_layer.detector.debounce import NofMDebounce


class AnomalyScorer(ABC):
    """Scores one control step's views; the step is anomalous iff its largest score >= `threshold`."""

    @property
    @abstractmethod
    def camera_keys(self) -> tuple[str, ...]:
        """The observation image keys it judges, each as uint8 (1, H, W, 3)."""

    @property
    @abstractmethod
    def state_keys(self) -> tuple[str, ...]:
        """Non-image observation keys it judges the frames with, each as float64 (1, S); may be empty."""

    @property
    @abstractmethod
    def history_keys(self) -> tuple[str, ...]:
        """The views `observe` keeps a history of on frames that are not scored; empty: `observe` need
        not be called."""

    @property
    @abstractmethod
    def threshold(self) -> float:
        """The alarm level of the largest member score."""

    @property
    @abstractmethod
    def start_threshold(self) -> float | None:
        """The level an episode's first frame is judged against alone (the start check), or None."""

    @abstractmethod
    def score_views(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """{view key: (1, ...) array} -> {member name: float (1,) scores}, one entry per member."""

    @abstractmethod
    def make_debouncer(self) -> NofMDebounce:
        """A fresh N-of-M debouncer with the window the threshold was calibrated with."""

    @abstractmethod
    def reset(self) -> None:
        """A new episode starts: a temporal member forgets the last one's frames."""

    @abstractmethod
    def observe(self, views: dict[str, np.ndarray]) -> None:
        """Views of a frame that is not scored (detection stride), restricted to `history_keys`."""

    def anomaly_maps(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """{camera key: float32 (1, H, W) per-pixel anomaly} for the cameras whose members localise (the
        frame members with a patch bank), in units of a high quantile of nominal patches; empty for a
        scorer that localises nothing. Called on alarmed frames only, never on the scoring path
        (docs/decisions/0027-anomaly-maps.md)."""
        return {}

    def close(self) -> None:  # noqa: B027 - only a detector holding a process or threads overrides it
        """Releases what the detector holds (a worker process); a no-op for an in-process detector."""


def operating_point(threshold_info: dict, method: str | float) -> tuple[float, dict]:
    """(threshold, threshold_info) for a stored candidate ("conformal", "max_f1", ...) or a given score."""
    candidates = threshold_info.get("candidates", {})
    try:
        value = float(method)
    except ValueError:
        value = None
    if value is not None:
        if not np.isfinite(value):
            raise ValueError(f"a threshold must be a finite score, got {method!r}")
        return value, {"value": value, "method": "given", "candidates": candidates}
    if method not in candidates:
        raise ValueError(f"this detector stores no {method!r} threshold; it has {sorted(candidates)}")
    chosen = candidates[method]
    return float(chosen["value"]), {**chosen, "candidates": candidates}


def start_threshold_of(threshold_info: dict) -> float | None:
    """The stored `start` operating point (for the safety layer's start check), or None."""
    start = threshold_info.get("candidates", {}).get("start")
    return None if start is None else float(start["value"])


class CalibratedScorer(AnomalyScorer):
    """An in-process scorer that keeps its operating points: the threshold in use, every candidate the
    training stored beside it (`threshold_info`), and the debounce window they were calibrated with.
    Subclasses set `threshold`, `threshold_info`, `debounce_n` and `debounce_m` in their constructor."""

    threshold_info: dict
    debounce_n: int
    debounce_m: int

    @property
    def threshold(self) -> float:
        return self._threshold

    @threshold.setter
    def threshold(self, value: float) -> None:
        self._threshold = float(value)

    @property
    def start_threshold(self) -> float | None:
        """The stored `start` operating point (`start_conformal_threshold`), or None."""
        return start_threshold_of(self.threshold_info)

    def use_threshold(self, method: str | float) -> None:
        """Switches to another operating point stored with the artifact (e.g. "conformal" or "max_f1"), or
        to a given score (a number, e.g. read off the report's score histogram), so a deployment can trade
        recall for false alarms without retraining."""
        self.threshold, self.threshold_info = operating_point(self.threshold_info, method)

    def make_debouncer(self) -> NofMDebounce:
        return NofMDebounce(self.debounce_n, self.debounce_m)
