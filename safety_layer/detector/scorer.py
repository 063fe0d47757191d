"""AnomalyScorer: the one detector interface the safety layer calls.

A single-camera member (`DetectorMember`), a multi-member ensemble (`MultiCameraDetector`) and a
detector scoring in a worker process (`DetectorProcess`) all implement it, so the layer never probes a
detector for optional attributes (docs/decisions/0003-one-detector-interface.md).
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

    def close(self) -> None:  # noqa: B027 - only a detector holding a process or threads overrides it
        """Releases what the detector holds (a worker process); a no-op for an in-process detector."""
