"""The episode splits of a training: which episodes fill the bank, calibrate the threshold, fit it, test it.

Episodes, not frames, are split: frames of one rollout are near-duplicates, so a frame-level split
would put a test frame's twin in the bank or in the threshold's fitting set. The split is drawn once
per training (`split_datasets`), from what every camera's frames share (episode indices, success and
anomaly labels), and each camera's frames are cut along it (`SplitFrames.of`): every member of a
multi-camera detector is built, calibrated and tested on the same episodes.
"""

from dataclasses import dataclass

import numpy as np

from safety_layer.detector.data import FrameSet


def held_out_count(n_episodes: int, fraction: float) -> int:
    """How many of `n_episodes` (>= 2) `split_episodes` holds out: `fraction` of them, at least one on
    each side."""
    return min(n_episodes - 1, max(1, round(fraction * n_episodes)))


def split_episodes(episodes: np.ndarray, fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(rest, held_out): a random `fraction` of episodes, at least one on each side."""
    episodes = rng.permutation(episodes)
    n_held = held_out_count(len(episodes), fraction)
    return np.sort(episodes[n_held:]), np.sort(episodes[:n_held])


def split_labelled(val: FrameSet, fit_fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(fit, test) episodes of a labelled validation set for threshold fitting and testing, stratified
    by anomalous / nominal episodes."""
    anomalous_eps = np.unique(val.episode_index[val.anomaly])
    nominal_eps = np.setdiff1d(val.episodes, anomalous_eps)
    fit, test = [], []
    for group in (anomalous_eps, nominal_eps):
        if len(group) >= 2:
            rest, held = split_episodes(group, 1.0 - fit_fraction, rng)
            fit.extend(rest)
            test.extend(held)
        else:
            fit.extend(group)
    if not test:
        raise ValueError("the validation set needs at least 2 episodes to keep a held-out test split")
    return np.sort(np.asarray(fit, dtype=np.int64)), np.sort(np.asarray(test, dtype=np.int64))


@dataclass
class TrainingFrames:
    """One camera's frames of every dataset a training was given (None: not given)."""

    nominal: FrameSet
    val: FrameSet | None = None
    test: FrameSet | None = None
    rollouts: FrameSet | None = None  # their successful episodes only


@dataclass(frozen=True)
class EpisodeSplits:
    """Each split's episodes, in the numbering of the dataset they come from."""

    bank: np.ndarray  # nominal episodes in the bank
    rollout_bank: np.ndarray | None  # rollout episodes that join them; None: no rollouts
    calibration: np.ndarray | None  # the threshold's held-out nominal episodes (of the rollouts when given)
    val_fit: np.ndarray | None  # labelled episodes that fit the threshold (of val)
    val_test: np.ndarray | None  # labelled episodes of the metrics (of test when given, else of val)


def split_datasets(frames: TrainingFrames, calibration_fraction: float, val_fit_fraction: float,
                   seed: int) -> EpisodeSplits:
    """The episode splits, drawn with `seed`: the policy's rollouts when given split between the bank
    (beside every nominal episode) and calibration, else the nominal episodes; the validation set between
    fitting and testing unless a test set is given."""
    rng = np.random.default_rng(seed)
    nominal, val, test, rollouts = frames.nominal, frames.val, frames.test, frames.rollouts
    rollout_bank = None
    if rollouts is not None:
        bank = nominal.episodes
        rollout_bank, calibration = split_episodes(rollouts.episodes, calibration_fraction, rng)
    elif len(nominal.episodes) >= 2 and calibration_fraction > 0:
        bank, calibration = split_episodes(nominal.episodes, calibration_fraction, rng)
    elif val is not None:
        bank, calibration = nominal.episodes, None
    else:
        raise ValueError("with no validation set the nominal dataset needs >= 2 episodes, so that some can be "
                         "held out to calibrate the threshold")
    if test is not None:
        val_fit, val_test = val.episodes, test.episodes
    elif val is not None:
        val_fit, val_test = split_labelled(val, val_fit_fraction, rng)
    else:
        val_fit, val_test = None, None
    return EpisodeSplits(bank, rollout_bank, calibration, val_fit, val_test)


@dataclass
class SplitFrames:
    """One camera's frames of each split (None: the training has no such split)."""

    bank: FrameSet
    calibration: FrameSet | None
    val_fit: FrameSet | None
    val_test: FrameSet | None

    @classmethod
    def of(cls, frames: TrainingFrames, splits: EpisodeSplits) -> "SplitFrames":
        """`frames` cut along `splits`; rollout episodes in the bank are renumbered after the nominal ones."""
        bank = frames.nominal.select_episodes(splits.bank)
        if frames.rollouts is not None:
            bank = bank.concat(frames.rollouts.select_episodes(splits.rollout_bank))
        source = frames.rollouts if frames.rollouts is not None else frames.nominal
        labelled = frames.test if frames.test is not None else frames.val
        return cls(bank, None if splits.calibration is None else source.select_episodes(splits.calibration),
                   None if splits.val_fit is None else frames.val.select_episodes(splits.val_fit),
                   None if splits.val_test is None else labelled.select_episodes(splits.val_test))

    def scored(self) -> dict[str, FrameSet | None]:
        """The splits a member is scored on, by the names its report gives their scores."""
        return {"calibration": self.calibration, "val_fit": self.val_fit, "val_test": self.val_test}

    def episodes(self, calibration_source: str) -> dict:
        """The report's `splits`: each split's episodes, and where the calibration episodes come from."""
        def listed(frames: FrameSet | None) -> list[int]:
            return [] if frames is None else frames.episodes.tolist()
        return {"bank_episodes": listed(self.bank), "calibration_episodes": listed(self.calibration),
                "calibration_source": calibration_source, "val_fit_episodes": listed(self.val_fit),
                "val_test_episodes": listed(self.val_test)}
