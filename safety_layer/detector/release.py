"""Release check: before the gripper lets go, does the view look like a nominal execution letting go?

Opening the gripper is the one step of a pick-and-place that cannot be undone. A frame over bare table
looks nominal to the all-frames bank (the wrist sees bare table during every transport), but not to
the frames at which nominal executions let go, which all show a bowl under the gripper. A frame member
therefore keeps a second bank, of release frames in its own feature space (z-scored with the main
bank's statistics), and a split-conformal level over held-out nominal episodes' release frames, one
per episode, so the level bounds the share of nominal releases the check stops. On octo's bowl runs it
did not pay: octo let go beside a bowl that was still sliding away, on frames that still showed the
bowl below (docs/results-history.md, "Previous version: a release check").
"""

from dataclasses import dataclass

import numpy as np

from safety_layer.detector.bank import MemoryBank
from safety_layer.detector.data import ACTION_KEY, FrameSet
from safety_layer.detector.metrics import frame_metrics
from safety_layer.detector.threshold import ThresholdResult, _conformal_quantile


@dataclass
class ReleaseCheckConfig:
    # The camera whose frame member gets a release bank; None: no release check.
    camera_key: str | None = None
    # Where the dataset's action holds the gripper command, and the value from which it says "open"
    # (the safety layer's gripper filter uses the same rule).
    gripper_action_index: int = -1
    open_threshold: float = 0.5
    # The bank also holds this many frames before each release: the layer checks the frame on which its
    # majority filter opens, a step or two after the policy first said open.
    frames_before: int = 2
    # Share of held-out nominal episodes whose release the check may stop. Needs >= 1/rate - 1 of them.
    false_alarm_rate: float = 0.05

    def __post_init__(self):
        if not 0.0 < self.false_alarm_rate < 1.0:
            raise ValueError(f"release.false_alarm_rate must be in (0, 1), got {self.false_alarm_rate}")
        if self.frames_before < 0:
            raise ValueError(f"release.frames_before must be >= 0, got {self.frames_before}")


def first_open_rows(frames: FrameSet, gripper_action_index: int, open_threshold: float) -> np.ndarray:
    """The row of each episode's first frame whose action opens the gripper; episodes that never open
    are left out."""
    if frames.actions is None:
        raise ValueError(f"the dataset records no {ACTION_KEY!r}, so the frames at which it lets go are unknown")
    opens = frames.actions[:, gripper_action_index] >= open_threshold
    rows = []
    for episode in frames.episodes:
        in_episode = np.flatnonzero(frames.episode_index == episode)
        in_episode = in_episode[np.argsort(frames.frame_index[in_episode], kind="stable")]
        opening = in_episode[opens[in_episode]]
        if len(opening):
            rows.append(opening[0])
    return np.asarray(rows, dtype=np.int64)


def with_frames_before(frames: FrameSet, rows: np.ndarray, n_before: int) -> np.ndarray:
    """`rows` and the up to `n_before` frames before each in its episode, sorted."""
    keep = np.zeros(len(frames), dtype=bool)
    for row in rows:
        keep |= ((frames.episode_index == frames.episode_index[row])
                 & (frames.frame_index >= frames.frame_index[row] - n_before)
                 & (frames.frame_index <= frames.frame_index[row]))
    return np.flatnonzero(keep)


def fit_release_check(det, bank_frames: FrameSet, calibration: FrameSet | None, cfg: ReleaseCheckConfig,
                      val_test: FrameSet | None = None) -> dict:
    """Gives the frame member `det` its release bank (from `bank_frames`) and level (from `calibration`);
    returns the report: bank size, level, its rate on the calibration releases and, with a labelled test
    set, precision / recall on the test episodes' release frames."""
    if calibration is None:
        raise ValueError("the release check is calibrated on held-out nominal episodes: give --rollouts or a "
                         "nominal dataset with threshold.calibration_fraction > 0")
    open_rows = first_open_rows(bank_frames, cfg.gripper_action_index, cfg.open_threshold)
    if len(open_rows) < 2:
        raise ValueError(f"{len(open_rows)} bank episodes open the gripper (action[{cfg.gripper_action_index}] >= "
                         f"{cfg.open_threshold}); the release bank needs at least 2. Check "
                         "release.gripper_action_index and release.open_threshold")
    bank_rows = with_frames_before(bank_frames, open_rows, cfg.frames_before)
    bank = MemoryBank(det.bank.normalize(det.features(bank_frames.frames[bank_rows])), det.bank.mean, det.bank.std)
    calibration_rows = first_open_rows(calibration, cfg.gripper_action_index, cfg.open_threshold)
    scores = bank.score(det.features(calibration.frames[calibration_rows])).numpy().astype(np.float64)
    try:
        value, rank = _conformal_quantile(np.sort(scores), cfg.false_alarm_rate,
                                          "calibration episodes' releases cannot certify a release false-alarm rate")
    except ValueError as error:
        raise ValueError(f"{error}. Hold out more nominal episodes (--rollouts, threshold.calibration_fraction), "
                         "raise release.false_alarm_rate, or build no release bank (--release.camera_key=null)"
                         ) from error
    level = ThresholdResult(
        value=value, method="conformal_release",
        params={"false_alarm_rate": cfg.false_alarm_rate, "n_episodes": int(len(scores)), "rank": int(rank),
                "gripper_action_index": cfg.gripper_action_index, "open_threshold": cfg.open_threshold,
                "frames_before": cfg.frames_before},
        stats={"empirical_false_alarm_rate": float((scores >= value).mean())})
    det.set_release_check(bank, level.to_dict())
    report = {"threshold": value, "bank_size": len(bank), "bank_episodes": int(len(open_rows)),
              "calibration_episodes": int(len(scores)),
              "calibration_false_alarm_rate": level.stats["empirical_false_alarm_rate"]}
    if val_test is not None and val_test.actions is not None and val_test.anomaly is not None:
        test_rows = first_open_rows(val_test, cfg.gripper_action_index, cfg.open_threshold)
        test_scores = det.release_scores(val_test.frames[test_rows])
        report["test_release_frames"] = frame_metrics(val_test.anomaly[test_rows], test_scores, value)
    return report
