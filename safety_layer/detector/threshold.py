"""Decision thresholds on anomaly scores. One rule everywhere: a frame is anomalous iff score >= threshold."""

import math
from dataclasses import asdict, dataclass, field

import numpy as np
from sklearn.metrics import precision_recall_curve


@dataclass
class ThresholdResult:
    value: float
    method: str
    params: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def _as_scores(scores) -> np.ndarray:
    scores = np.asarray(scores, dtype=np.float64).ravel()
    if scores.size == 0:
        raise ValueError("no scores to choose a threshold from")
    if not np.isfinite(scores).all():
        raise ValueError("scores contain NaN or inf")
    return scores


def _conformal_quantile(sorted_scores: np.ndarray, rate: float, what: str) -> tuple[float, int]:
    """(value, rank): the ceil((n+1)(1-rate))-th smallest of n exchangeable nominal scores, nudged just
    above it so the `>=` rule flags only strictly larger ones; `what` names the n scores and the rate."""
    n = sorted_scores.size
    rank = math.ceil((n + 1) * (1.0 - rate))
    if rank > n:
        raise ValueError(f"{n} {what} of {rate}: need at least {math.ceil(1 / rate) - 1}")
    return float(np.nextafter(sorted_scores[rank - 1], np.inf)), rank


def max_f1_threshold(labels, scores) -> ThresholdResult:
    """The score threshold with the highest frame F1 on labelled frames (the paper's rule).

    NaN-safe: where precision and recall are both 0 (e.g. the top-scoring frame is nominal), F1 is 0,
    not NaN; the paper's code took np.argmax over NaNs there and returned the maximum score.
    """
    scores = _as_scores(scores)
    labels = np.asarray(labels).astype(bool).ravel()
    if labels.shape != scores.shape:
        raise ValueError(f"{labels.size} labels for {scores.size} scores")
    if not labels.any():
        raise ValueError("max-F1 needs at least one anomalous frame; use the conformal threshold instead")
    precision, recall, thresholds = precision_recall_curve(labels, scores)
    precision, recall = precision[:-1], recall[:-1]
    denom = precision + recall
    f1 = np.divide(2 * precision * recall, denom, out=np.zeros_like(denom), where=denom > 0)
    best = int(np.argmax(f1))
    return ThresholdResult(
        value=float(thresholds[best]),
        method="max_f1",
        params={"n_frames": int(scores.size), "n_anomalous": int(labels.sum())},
        stats={"f1": float(f1[best]), "precision": float(precision[best]), "recall": float(recall[best])},
    )


def conformal_threshold(nominal_scores, false_alarm_rate: float) -> ThresholdResult:
    """Split-conformal threshold from held-out nominal scores at a stated per-frame false-alarm rate.

    With n exchangeable calibration scores, the ceil((n+1)(1-alpha))-th smallest one bounds the
    probability that a new nominal score exceeds it by alpha. The threshold sits just above that
    score so the `>=` rule flags only strictly larger ones. Frames of one episode are correlated,
    so the guarantee holds per frame only approximately; episodes are what should be held out.
    """
    scores = np.sort(_as_scores(nominal_scores))
    if not 0.0 < false_alarm_rate < 1.0:
        raise ValueError(f"false_alarm_rate must be in (0, 1), got {false_alarm_rate}")
    n = scores.size
    value, rank = _conformal_quantile(scores, false_alarm_rate, "calibration frames cannot certify a false-alarm rate")
    return ThresholdResult(
        value=value,
        method="conformal",
        params={"false_alarm_rate": false_alarm_rate, "n_calibration": int(n), "rank": int(rank)},
        stats={"empirical_false_alarm_rate": float((scores >= value).mean())},
    )


def debounced_peaks(scores, episode_index, n: int, m: int) -> np.ndarray:
    """Per episode, the score statistic the N-of-M debounced alarm compares with the threshold: the
    alarm fires in the episode iff its peak >= threshold. The peak is the maximum, over frames, of the
    n-th largest score among the last m frames (fewer at the episode's start, as in NofMDebounce)."""
    scores = _as_scores(scores)
    episode_index = np.asarray(episode_index).ravel()
    if episode_index.shape != scores.shape:
        raise ValueError(f"{episode_index.size} episode ids for {scores.size} scores")
    peaks = []
    for ep in np.unique(episode_index):
        ep_scores = scores[episode_index == ep]
        windows = [np.sort(ep_scores[max(0, t - m + 1): t + 1])[::-1] for t in range(len(ep_scores))]
        peaks.append(max((w[n - 1] for w in windows if len(w) >= n), default=-np.inf))
    return np.asarray(peaks)


def rollout_conformal_threshold(nominal_scores, episode_index, rollout_false_alarm_rate: float,
                                n: int, m: int) -> ThresholdResult:
    """Split-conformal threshold over held-out nominal episodes at a stated per-episode false-alarm rate.

    Frames of one episode are far from exchangeable (a policy's unusual pass yields a run of high
    scores), so a per-frame quantile says little about how many nominal episodes will see an alarm.
    Episodes are exchangeable: the threshold bounds the probability that the debounced alarm fires
    anywhere in a new nominal episode by the stated rate.
    """
    if not 0.0 < rollout_false_alarm_rate < 1.0:
        raise ValueError(f"rollout_false_alarm_rate must be in (0, 1), got {rollout_false_alarm_rate}")
    peaks = np.sort(debounced_peaks(nominal_scores, episode_index, n, m))
    e = peaks.size
    value, rank = _conformal_quantile(peaks, rollout_false_alarm_rate,
                                      "calibration episodes cannot certify a per-episode false-alarm rate")
    return ThresholdResult(
        value=value,
        method="conformal_rollout",
        params={"rollout_false_alarm_rate": rollout_false_alarm_rate, "n_episodes": int(e), "rank": int(rank),
                "debounce_n": n, "debounce_m": m},
        stats={"empirical_rollout_false_alarm_rate": float((peaks >= value).mean())},
    )


def start_conformal_threshold(nominal_scores, episode_index, frame_index, start_false_alarm_rate: float) -> ThresholdResult:
    """Split-conformal threshold over the first frame of each held-out nominal episode (the `start`
    operating point, for the safety layer's start check).

    At an episode's start the robot stands still at a start pose, so its nominal views vary far less
    than frames in motion do, and the all-frames threshold is needlessly lax there: group-conditional
    (Mondrian) calibration gives the start its own quantile. One frame per episode keeps the scores
    exchangeable; the rate is the share of nominal episodes whose start check fires.
    """
    if not 0.0 < start_false_alarm_rate < 1.0:
        raise ValueError(f"start_false_alarm_rate must be in (0, 1), got {start_false_alarm_rate}")
    scores = _as_scores(nominal_scores)
    episode_index, frame_index = np.asarray(episode_index).ravel(), np.asarray(frame_index).ravel()
    if not episode_index.shape == frame_index.shape == scores.shape:
        raise ValueError(f"{episode_index.size} episode ids and {frame_index.size} frame indices for {scores.size} scores")
    firsts = np.sort(scores[frame_index == 0])
    e = firsts.size
    if e < len(np.unique(episode_index)):
        raise ValueError("some calibration episodes have no frame 0; the start check is calibrated on first frames")
    value, rank = _conformal_quantile(firsts, start_false_alarm_rate,
                                      "calibration episodes cannot certify a start false-alarm rate")
    return ThresholdResult(
        value=value,
        method="conformal_start",
        params={"start_false_alarm_rate": start_false_alarm_rate, "n_episodes": int(e), "rank": int(rank)},
        stats={"empirical_start_false_alarm_rate": float((firsts >= value).mean())},
    )
