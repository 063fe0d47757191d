"""A temporal detector: how a fixed camera's view changed over the last few frames.

A single frame cannot show a bowl that is being shaken or pushed across the table: every frame of it
looks like a bowl at a plausible place. The change between frames does. `MotionDetector` scores the
absolute difference between the newest frame and the one `lag` frames earlier (the episode's first
frame while fewer precede it) by its distance to a bank of nominal differences, which hold the arm's own
motion. It is stateful: frames must reach it in order, every one of them (`observe` takes in those the
safety layer does not score), and `reset` starts an episode. Offline, `lagged_differences` builds the
same differences for whole episodes at once.

In a nominal run the arm is the only thing that moves, so how the view changes follows from how the arm
moved. With `state_key`, the member is conditioned on the robot's state: each difference's features are
joined by the state's `state_indices` at the newest frame and at the frame `lag` earlier
(`lagged_states`), so the nearest nominal differences are those of the same arm motion, and a bowl that
moves while the arm's motion does not explain it stands out. The state's share of the distance is set
when the bank is built (`MemoryBank.from_raw_features`'s weights).
"""

from collections import deque

import numpy as np
import torch

from safety_layer.detector.detector import AnomalyDetector
from safety_layer.detector.preprocess import frames_to_tensor, validate_frames


def _absdiff(frames: np.ndarray, reference: np.ndarray) -> np.ndarray:
    return np.abs(frames.astype(np.int16) - reference.astype(np.int16)).astype(np.uint8)


def _lag_references(episode_index: np.ndarray, frame_index: np.ndarray, lag: int) -> np.ndarray:
    """Each frame's reference row: the frame `lag` earlier in its episode, or the episode's first."""
    if lag < 1:
        raise ValueError(f"lag must be >= 1 frame, got {lag}")
    n = len(episode_index)
    starts = np.ones(n, bool)
    starts[1:] = episode_index[1:] != episode_index[:-1]
    in_order = frame_index[1:] == frame_index[:-1] + 1
    if not np.all(in_order | starts[1:]):
        raise ValueError("frames must be stored episode by episode with consecutive frame indices, "
                         "or the differences would span gaps")
    first = np.maximum.accumulate(np.where(starts, np.arange(n), 0))
    return np.maximum(np.arange(n) - lag, first)


def lagged_differences(frames: np.ndarray, episode_index: np.ndarray, frame_index: np.ndarray, lag: int) -> np.ndarray:
    """|frame_t - frame_max(t - lag, first)| per episode, for frames stored episode by episode in order;
    exactly what a `MotionDetector` reset at each episode start computes frame by frame."""
    reference = _lag_references(episode_index, frame_index, lag)
    return np.concatenate([_absdiff(frames[i : i + 256], frames[reference[i : i + 256]])
                           for i in range(0, len(frames), 256)])


def lagged_states(states: np.ndarray, episode_index: np.ndarray, frame_index: np.ndarray, lag: int,
                  indices: list[int]) -> np.ndarray:
    """[state_t[indices], state_max(t - lag, first)[indices]] per frame, float32 (N, 2 * len(indices)):
    the robot's state at both ends of each `lagged_differences` difference."""
    states = _checked_states(states, indices)
    reference = _lag_references(episode_index, frame_index, lag)
    return np.concatenate([states[:, indices], states[reference][:, indices]], axis=1).astype(np.float32)


def _checked_states(states, indices: list[int]) -> np.ndarray:
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2 or states.shape[1] <= max(indices):
        raise ValueError(f"robot states must be (B, S) with S > {max(indices)} (state_indices {indices}), "
                         f"got shape {states.shape}")
    if not np.isfinite(states[:, indices]).all():
        raise ValueError("robot state holds NaN or inf: the arm's motion cannot be judged")
    return states


class MotionDetector(AnomalyDetector):
    """An `AnomalyDetector` whose features describe the change over `lag` frames instead of one frame.
    `features` takes difference images (uint8, from `lagged_differences`); `score` takes camera frames
    in order and keeps the last `lag` of them."""

    kind = "motion"
    kind_params = ("lag", "state_key", "state_indices")

    def __init__(self, backbone, bank, *, lag: int = 3, state_key: str | None = None,
                 state_indices: list[int] | None = None, **kwargs):
        if lag < 1:
            raise ValueError(f"lag must be >= 1 frame, got {lag}")
        if (state_key is None) != (not state_indices):
            raise ValueError("conditioning on the robot state needs both state_key and state_indices, got "
                             f"{state_key!r} and {state_indices!r}")
        self.lag = int(lag)
        self.state_key = state_key
        self.state_indices = None if state_key is None else [int(i) for i in state_indices]
        self._history: deque[np.ndarray] = deque(maxlen=self.lag)
        self._state_history: deque[np.ndarray] = deque(maxlen=self.lag)
        super().__init__(backbone, bank, **kwargs)

    @classmethod
    def _conditioning_dim(cls, kind_params: dict) -> int:
        state_key, state_indices = kind_params.get("state_key"), kind_params.get("state_indices") or []
        return 0 if state_key is None else 2 * len(state_indices)

    @property
    def state_keys(self) -> tuple[str, ...]:
        return () if self.state_key is None else (self.state_key,)

    @property
    def history_keys(self) -> tuple[str, ...]:
        return (self.camera_key, *self.state_keys)

    def _to_tensor(self, frames: np.ndarray) -> torch.Tensor:
        # Differences are centred at 0, not photographs: ImageNet's mean and std do not apply.
        return frames_to_tensor(frames, self.image_size, self.device, self.roi, imagenet_normalize=False)

    def reset(self) -> None:
        self._history.clear()
        self._state_history.clear()

    def _differences(self, frames: np.ndarray) -> np.ndarray:
        """Each frame's difference to the frame `lag` earlier; takes the frames into the history."""
        frames = validate_frames(frames, self.frame_hw)
        out = np.empty_like(frames)
        for i, frame in enumerate(frames):
            reference = self._history[0] if self._history else frame
            out[i] = _absdiff(frame, reference)
            self._history.append(frame.copy())
        return out

    def _lagged_states(self, states) -> np.ndarray:
        """Like `_differences`, for the robot states of the same frames: [now, `lag` frames earlier]."""
        states = _checked_states(states, self.state_indices)[:, self.state_indices]
        out = np.empty((len(states), 2 * states.shape[1]), np.float32)
        for i, state in enumerate(states):
            out[i] = np.concatenate([state, self._state_history[0] if self._state_history else state])
            self._state_history.append(state.copy())
        return out

    def score(self, frames: np.ndarray, states: np.ndarray | None = None) -> np.ndarray:
        """Scores the next frames of the episode, in order (B, H, W, 3) -> (B,); a state-conditioned
        member also takes the robot's states at those frames (B, S)."""
        if self.state_key is not None and states is None:
            raise ValueError(f"this temporal member judges the arm's motion from {self.state_key!r}: pass the "
                             "states of the frames (score_views takes them from the views)")
        # States and frames are both checked before either history takes them in, so the two stay aligned.
        if self.state_key is not None and len(_checked_states(states, self.state_indices)) != len(frames):
            raise ValueError(f"{len(frames)} frames but {len(states)} states")
        features = self.features(self._differences(frames))
        if self.state_key is not None:
            features = torch.cat([features, torch.from_numpy(self._lagged_states(states))], dim=1)
        return self.bank.score(features).numpy().astype(np.float32)

    def score_views(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        missing = [k for k in (self.camera_key, *self.state_keys) if k not in views]
        if missing:
            raise KeyError(f"no {missing} in the views (got {sorted(views)})")
        states = None if self.state_key is None else views[self.state_key]
        return {self.camera_key: self.score(views[self.camera_key], states)}

    def observe(self, views: dict[str, np.ndarray]) -> None:
        missing = [k for k in (self.camera_key, *self.state_keys) if k not in views]
        if missing:
            raise KeyError(f"no {missing} in the views (got {sorted(views)})")
        frames = validate_frames(views[self.camera_key], self.frame_hw)
        if self.state_key is not None:
            self._lagged_states(views[self.state_key])
        for frame in frames:
            self._history.append(frame.copy())
