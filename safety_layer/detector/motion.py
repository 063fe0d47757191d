"""A temporal detector: how a fixed camera's view changed over the last few frames.

A single frame cannot show a bowl that is being shaken or pushed across the table: every frame of it
looks like a bowl at a plausible place. The change between frames does. `MotionDetector` scores the
absolute difference between the newest frame and the one `lag` frames earlier (the episode's first
frame while fewer precede it) by its distance to a bank of nominal differences, which hold the arm's own
motion. It is stateful: frames must reach it in order, every one of them (`observe` takes in those the
safety layer does not score), and `reset` starts an episode. Offline, `lagged_differences` builds the
same differences for whole episodes at once.
"""

from collections import deque

import numpy as np
import torch

from safety_layer.detector.detector import AnomalyDetector
from safety_layer.detector.preprocess import frames_to_tensor, validate_frames


def _absdiff(frames: np.ndarray, reference: np.ndarray) -> np.ndarray:
    return np.abs(frames.astype(np.int16) - reference.astype(np.int16)).astype(np.uint8)


def lagged_differences(frames: np.ndarray, episode_index: np.ndarray, frame_index: np.ndarray, lag: int) -> np.ndarray:
    """|frame_t - frame_max(t - lag, first)| per episode, for frames stored episode by episode in order;
    exactly what a `MotionDetector` reset at each episode start computes frame by frame."""
    if lag < 1:
        raise ValueError(f"lag must be >= 1 frame, got {lag}")
    n = len(frames)
    starts = np.ones(n, bool)
    starts[1:] = episode_index[1:] != episode_index[:-1]
    in_order = frame_index[1:] == frame_index[:-1] + 1
    if not np.all(in_order | starts[1:]):
        raise ValueError("frames must be stored episode by episode with consecutive frame indices, "
                         "or the differences would span gaps")
    first = np.maximum.accumulate(np.where(starts, np.arange(n), 0))
    reference = np.maximum(np.arange(n) - lag, first)
    return np.concatenate([_absdiff(frames[i : i + 256], frames[reference[i : i + 256]]) for i in range(0, n, 256)])


class MotionDetector(AnomalyDetector):
    """An `AnomalyDetector` whose features describe the change over `lag` frames instead of one frame.
    `features` takes difference images (uint8, from `lagged_differences`); `score` takes camera frames
    in order and keeps the last `lag` of them."""

    kind = "motion"
    kind_params = ("lag",)

    def __init__(self, backbone, bank, *, lag: int = 3, **kwargs):
        if lag < 1:
            raise ValueError(f"lag must be >= 1 frame, got {lag}")
        self.lag = int(lag)
        self._history: deque[np.ndarray] = deque(maxlen=self.lag)
        super().__init__(backbone, bank, **kwargs)

    def _to_tensor(self, frames: np.ndarray) -> torch.Tensor:
        # Differences are centred at 0, not photographs: ImageNet's mean and std do not apply.
        return frames_to_tensor(frames, self.image_size, self.device, self.roi, imagenet_normalize=False)

    def reset(self) -> None:
        self._history.clear()

    def _differences(self, frames: np.ndarray) -> np.ndarray:
        """Each frame's difference to the frame `lag` earlier; takes the frames into the history."""
        frames = validate_frames(frames, self.frame_hw)
        out = np.empty_like(frames)
        for i, frame in enumerate(frames):
            reference = self._history[0] if self._history else frame
            out[i] = _absdiff(frame, reference)
            self._history.append(frame.copy())
        return out

    def score(self, frames: np.ndarray) -> np.ndarray:
        """Scores the next frames of the episode, in order (B, H, W, 3) -> (B,)."""
        return self.bank.score(self.features(self._differences(frames))).numpy().astype(np.float32)

    def observe(self, views: dict[str, np.ndarray]) -> None:
        if self.camera_key not in views:
            raise KeyError(f"no frames of camera {self.camera_key!r} (got {sorted(views)})")
        for frame in validate_frames(views[self.camera_key], self.frame_hw):
            self._history.append(frame.copy())
