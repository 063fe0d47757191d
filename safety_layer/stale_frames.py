"""Stale and out-of-order input: a camera driver that stalls and keeps returning its last frame would
otherwise leave the arm moving blind (docs/decisions/0019-fail-safe-envelope.md).

A frame is stale when it equals the camera's previous one while the end effector moved more than
`min_motion` since that frame: a moving wrist camera always sees a change, a live sensor's noise too.
`max_stale_frames` stale frames in a row on one camera hold the arm still, on the steps the policy would
drive it, until the camera's frame changes again (the ladder's motions go by the state). An observation
whose timestamp does not advance (when it has one) holds likewise at once. Frames are compared on
`sample_size` evenly spaced values, not in full, to stay cheap (a 128x128 frame: ~5 us).
"""

import math
from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class StaleInputConfig:
    enabled: bool = True
    # Stale frames in a row on one camera that hold the arm still.
    max_stale_frames: int = 3
    # End-effector motion since the previous frame (max over axes, state units: metres) above which an
    # unchanged frame is stale; below it a still scene may well render the same.
    min_motion: float = 0.01
    # Values of a frame compared, evenly spaced (all of a frame no larger). A moving camera changes
    # nearly every value, a stalled one none.
    sample_size: int = 1024
    # The observation key of a capture timestamp (s); checked only where the observation has it.
    timestamp_key: str = "timestamp"

    def __post_init__(self):
        if self.max_stale_frames < 1 or self.sample_size < 1 or not self.min_motion > 0:
            raise ValueError(f"stale_input: max_stale_frames {self.max_stale_frames} and sample_size "
                             f"{self.sample_size} must be >= 1, min_motion {self.min_motion} > 0")


def frame_sample(frame, size: int) -> np.ndarray:
    """About `size` evenly spaced values of a camera's frame, as a copy."""
    stride = max(1, (frame.numel() if isinstance(frame, torch.Tensor) else np.size(frame)) // size)
    if isinstance(frame, torch.Tensor):
        frame = frame.detach()
        if frame.device.type != "cpu":  # move only the sample off the device
            return frame.reshape(-1)[::stride].cpu().numpy()
        frame = frame.numpy()  # no copy
    return np.ascontiguousarray(np.asarray(frame).reshape(-1)[::stride])


class StaleInputCheck:
    def __init__(self, config: StaleInputConfig, camera_keys: tuple[str, ...]):
        self.config, self.camera_keys = config, camera_keys
        self.reset()

    def reset(self) -> None:
        self._samples: dict[str, np.ndarray] = {}
        self._runs = dict.fromkeys(self.camera_keys, 0)
        self._ee_pos: np.ndarray | None = None
        self._timestamp: float | None = None

    def check(self, observation: dict, ee_pos: np.ndarray) -> tuple[list[str], str | None]:
        """(the cameras whose frame is stale this step, why to hold still or None). Call it only on an
        observation whose cameras were checked well-formed."""
        cfg = self.config
        if not cfg.enabled:
            return [], None
        problem = self._check_timestamp(observation.get(cfg.timestamp_key))
        moved = self._ee_pos is not None and float(np.max(np.abs(ee_pos - self._ee_pos))) > cfg.min_motion
        self._ee_pos = ee_pos
        stale = []
        for key in self.camera_keys:
            sample = frame_sample(observation[key], cfg.sample_size)
            previous = self._samples.get(key)
            self._samples[key] = sample
            if previous is None or not np.array_equal(previous, sample):
                self._runs[key] = 0
            elif moved:
                self._runs[key] += 1
                stale.append(key)
        frozen = [key for key, run in self._runs.items() if run >= cfg.max_stale_frames]
        if problem is None and frozen:
            problem = (f"camera {', '.join(frozen)} returned the same frame {cfg.max_stale_frames} times while "
                       "the arm moved: the camera has stalled")
        return stale, problem

    def _check_timestamp(self, value) -> str | None:
        if value is None:
            return None
        try:
            timestamp = float(torch.as_tensor(value).reshape(-1)[0])
        except Exception as error:
            return f"{self.config.timestamp_key} {value!r} is not a number ({type(error).__name__})"
        if not math.isfinite(timestamp):
            return f"{self.config.timestamp_key} is {timestamp}"
        previous, self._timestamp = self._timestamp, timestamp
        if previous is not None and timestamp <= previous:
            self._timestamp = previous  # judge the next observation against the newest time seen
            return f"{self.config.timestamp_key} {timestamp} does not advance past {previous}: stale or out-of-order input"
        return None
