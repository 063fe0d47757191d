"""N-of-M debounce: an alarm is raised when at least N of the last M frames were over threshold.

The paper's code used non-overlapping pairs (2-of-2 on frames 0-1, 2-3, ...), which misses two
anomalous frames that straddle a pair boundary; a sliding window does not.
"""

from collections import deque


class NofMDebounce:
    def __init__(self, n: int = 2, m: int = 2):
        if not (1 <= n <= m):
            raise ValueError(f"debounce needs 1 <= n <= m, got n={n}, m={m}")
        self.n, self.m = n, m
        self._window: deque[bool] = deque(maxlen=m)

    def update(self, over_threshold: bool) -> bool:
        """Adds one frame's decision; returns whether the alarm is active after it."""
        self._window.append(bool(over_threshold))
        return sum(self._window) >= self.n

    @property
    def has_hits(self) -> bool:
        """Whether a frame in the window was over threshold (the alarm may be about to rise)."""
        return any(self._window)

    def reset(self) -> None:
        self._window.clear()
