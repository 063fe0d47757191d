"""EpisodeFeed: what a benchmark scorer is told besides the views it scores (docs/decisions/0024-benchmark-protocol.md).

The oracle baseline scores the ground-truth label of the frame it judges, and the blind baseline draws
its alarms from a per-episode random process; neither can get that from the views. The rollout hands a
feed the episode's seed and parameters before its first step and each frame's `info["anomaly"]` (the
label of the step that produced the observation) before the layer judges that observation.
"""

from abc import ABC, abstractmethod


class EpisodeFeed(ABC):
    @abstractmethod
    def begin_episode(self, seed: int, params: dict) -> None:
        """A new episode with this seed; `params`: what the benchmark measured for it (may be empty)."""

    @abstractmethod
    def frame_label(self, anomaly: bool | None) -> None:
        """The ground truth of the frame the layer judges next (None: the env gives none)."""
