"""Majority filter over the policy's recent gripper commands.

A single spurious "open" from a stochastic policy drops the held object, and that cannot be undone;
the paper therefore opens only when at least 3 of the last 5 commands say so (Sec. IV-B).
"""

import math
from collections import deque
from dataclasses import dataclass


@dataclass
class GripperFilterConfig:
    window: int = 5
    open_votes: int = 3
    # A raw command >= open_threshold is a vote for "open".
    open_threshold: float = 0.5
    open_value: float = 1.0
    closed_value: float = 0.0
    enabled: bool = True
    # The gripper's command when an episode starts, as the robot's gripper stands at reset: the filter
    # begins with `window` votes for it. None begins with no votes, so closed (an object held at reset
    # stays held). A gripper open at reset needs it, or the filter closes it on the first step
    # (docs/decisions/0030-gripper-start.md).
    start_command: float | None = None

    def __post_init__(self):
        if self.start_command is not None and not math.isfinite(self.start_command):
            raise ValueError(f"gripper.start_command={self.start_command}: a finite command, or null to start closed")


class GripperMajorityFilter:
    """Opens when at least `open_votes` of the last `window` commands say open, else closes.

    Missing votes (fewer than `window` commands since reset) count as "closed": holding on is the
    safe default. `start_command`, or `prefill` passed to `reset`, starts from a known gripper state
    instead.
    """

    def __init__(
        self,
        window: int = 5,
        open_votes: int = 3,
        open_threshold: float = 0.5,
        open_value: float = 1.0,
        closed_value: float = 0.0,
        start_command: float | None = None,
    ):
        if not (1 <= open_votes <= window):
            raise ValueError(f"gripper filter needs 1 <= open_votes <= window, got {open_votes} of {window}")
        self.window, self.open_votes = window, open_votes
        self.open_threshold, self.open_value, self.closed_value = open_threshold, open_value, closed_value
        self.start_command = start_command
        self._votes: deque[bool] = deque(maxlen=window)
        self.reset()

    @classmethod
    def from_config(cls, config: GripperFilterConfig) -> "GripperMajorityFilter":
        return cls(config.window, config.open_votes, config.open_threshold, config.open_value,
                   config.closed_value, config.start_command)

    @property
    def current(self) -> float:
        """The last filtered command: what a hold-still action keeps the gripper at."""
        return self._current

    def __call__(self, command: float) -> float:
        """Adds one raw command and returns the filtered one."""
        self._votes.append(float(command) >= self.open_threshold)
        self._current = self.open_value if sum(self._votes) >= self.open_votes else self.closed_value
        return self._current

    def reset(self, prefill: float | None = None) -> None:
        """Forgets the votes; then `prefill` (default `start_command`) fills the window, when given."""
        self._votes.clear()
        self._current = self.closed_value
        prefill = self.start_command if prefill is None else prefill
        if prefill is not None:
            for _ in range(self.window):
                self(prefill)
