"""A small real anomaly scorer for the safety-layer tests (its own module, not conftest, so that a test
imports it by a name no other test folder's conftest shadows)."""

import numpy as np

from safety_layer.detector.debounce import NofMDebounce
from safety_layer.detector.scorer import AnomalyScorer


class BrightnessScorer(AnomalyScorer):
    """A real (if simple) anomaly scorer: darkness of the frame, so a black occluder scores high."""

    # Plain attributes in place of the interface's properties, so a test can set them.
    threshold: float = 0.5
    start_threshold: float | None = None
    state_keys: tuple[str, ...] = ()
    kind = "frame"  # as a MultiCameraDetector member: one frame at a time, named by its camera

    def __init__(self, camera_key: str = "observation.images.wrist", threshold: float = 0.5,
                 debounce_n: int = 2, debounce_m: int = 2):
        self.camera_key, self.threshold = camera_key, threshold
        self.debounce_n, self.debounce_m = debounce_n, debounce_m

    @property
    def camera_keys(self) -> tuple[str, ...]:
        return (self.camera_key,)

    @property
    def history_keys(self) -> tuple[str, ...]:
        return (*self.camera_keys, *self.state_keys)

    def score(self, frames: np.ndarray) -> np.ndarray:
        assert frames.dtype == np.uint8 and frames.ndim == 4 and frames.shape[-1] == 3
        return (1.0 - frames.reshape(len(frames), -1).mean(axis=1) / 255.0).astype(np.float32)

    def score_views(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {self.camera_key: self.score(views[self.camera_key])}

    def make_debouncer(self) -> NofMDebounce:
        return NofMDebounce(self.debounce_n, self.debounce_m)

    def reset(self) -> None:
        """Brightness needs no history."""

    def observe(self, views: dict[str, np.ndarray]) -> None:
        """Brightness needs no history."""
