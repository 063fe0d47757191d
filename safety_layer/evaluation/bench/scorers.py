"""The two baseline scorers of safety-bench, both `AnomalyScorer`s the layer calls as it calls a
detector, and `EpisodeFeed`s the rollout tells what they score (docs/decisions/0024-benchmark-protocol.md).

- `OracleScorer`: the ground-truth label of the frame it judges, alarm and clear at once (1-of-1): the
  upper bound of what detection can give the ladder.
- `BlindScorer`: alarms at random, independent of the scene: a two-state Markov chain over the scored
  frames whose onset and persistence probabilities are those of the detector's alarm on the same seed,
  so it pauses about as often and as long as the detector did, only never because of what it saw.
"""

from abc import abstractmethod
from dataclasses import dataclass

import numpy as np

from safety_layer.detector.debounce import NofMDebounce
from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.evaluation.episode_feed import EpisodeFeed

HIT, MISS = 1.0, 0.0


class _FeedScorer(AnomalyScorer, EpisodeFeed):
    """A scorer of no view: its score comes from the feed, so it judges no camera and keeps no history."""

    camera_keys: tuple[str, ...] = ()
    state_keys: tuple[str, ...] = ()
    history_keys: tuple[str, ...] = ()
    threshold: float = 0.5
    start_threshold: float | None = None
    member: str = ""

    def make_debouncer(self) -> NofMDebounce:
        return NofMDebounce(1, 1)  # the feed's alarm is already the debounced one

    def reset(self) -> None:
        """The feed's begin_episode starts the episode."""

    def observe(self, views: dict[str, np.ndarray]) -> None:
        """No history."""

    def score_views(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {self.member: np.array([HIT if self._alarm() else MISS])}

    @abstractmethod
    def _alarm(self) -> bool:
        """Whether the frame being scored raises the alarm."""


class OracleScorer(_FeedScorer):
    member = "oracle"

    def __init__(self):
        self._label: bool | None = None

    def begin_episode(self, seed: int, params: dict) -> None:
        self._label = None

    def frame_label(self, anomaly: bool | None) -> None:
        self._label = anomaly

    def _alarm(self) -> bool:
        if self._label is None:  # the layer holds on a scorer that raises (fail safe)
            raise RuntimeError("the oracle needs the env's info['anomaly'] label, which this env does not give")
        return self._label


@dataclass(frozen=True)
class AlarmProcess:
    """P(alarm on a scored frame | no alarm on the last one) and P(alarm | alarm on the last one)."""

    onset: float
    stay: float

    @classmethod
    def of_episode(cls, episode: dict) -> "AlarmProcess":
        """Matched to an episode's debounced alarm over its scored frames (`alarm_transitions`)."""
        t = episode["alarm_transitions"]
        misses, hits = t["miss_miss"] + t["miss_hit"], t["hit_hit"] + t["hit_miss"]
        return cls(t["miss_hit"] / misses if misses else 0.0, t["hit_hit"] / hits if hits else 0.0)


class BlindScorer(_FeedScorer):
    """`begin_episode` takes {"onset": p, "stay": q} (an `AlarmProcess`) and reseeds from the episode's
    seed, so an episode's alarms do not depend on which worker ran it or what ran before."""

    member = "blind"

    def __init__(self):
        self._process, self._rng, self._last = AlarmProcess(0.0, 0.0), np.random.default_rng(0), False

    def begin_episode(self, seed: int, params: dict) -> None:
        self._process = AlarmProcess(float(params["onset"]), float(params["stay"]))
        self._rng, self._last = np.random.default_rng([seed, 0xB11D]), False

    def frame_label(self, anomaly: bool | None) -> None:
        """Blind: the label is not used."""

    def _alarm(self) -> bool:
        p = self._process.stay if self._last else self._process.onset
        self._last = bool(self._rng.random() < p)
        return self._last


SCORERS = {"oracle": OracleScorer, "blind": BlindScorer}
