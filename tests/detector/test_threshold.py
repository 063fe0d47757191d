
import numpy as np
import pytest
from sklearn.metrics import precision_recall_curve

from safety_layer.detector.calibration import calibrate
from safety_layer.detector.data import FrameSet
from safety_layer.detector.metrics import debounced_alarms
from safety_layer.detector.splits import SplitFrames
from safety_layer.detector.threshold import (
    conformal_threshold,
    debounced_peaks,
    max_f1_threshold,
    rollout_conformal_threshold,
    start_conformal_threshold,
)
from safety_layer.detector.train_config import ThresholdConfig


def test_max_f1_picks_the_separating_score():
    scores = np.array([1.0, 2.0, 3.0, 10.0, 11.0, 12.0])
    labels = np.array([0, 0, 0, 1, 1, 1])
    result = max_f1_threshold(labels, scores)
    assert result.value == 10.0
    assert result.stats["f1"] == pytest.approx(1.0)
    assert ((scores >= result.value) == labels.astype(bool)).all()


def test_max_f1_is_nan_safe_when_the_top_score_is_nominal():
    # The paper's toy case: the highest-scoring frame is nominal, so P = R = 0 there and F1 is NaN.
    scores = np.array([10.0, 12.0, 20.0, 31.0, 35.0, 40.0, 50.0])
    labels = np.array([0, 0, 0, 1, 1, 1, 0])
    precision, recall, thresholds = precision_recall_curve(labels, scores)
    with np.errstate(invalid="ignore", divide="ignore"):
        naive_f1 = 2 * precision * recall / (precision + recall)
    assert thresholds[np.argmax(naive_f1[:-1])] == 50.0  # what the paper's code returns
    result = max_f1_threshold(labels, scores)
    assert result.value == 31.0
    assert result.stats["precision"] == pytest.approx(0.75) and result.stats["recall"] == pytest.approx(1.0)


def test_max_f1_rejects_sets_without_anomalies_and_nan_scores():
    with pytest.raises(ValueError, match="at least one anomalous"):
        max_f1_threshold(np.zeros(4), np.arange(4.0))
    with pytest.raises(ValueError, match="NaN"):
        max_f1_threshold(np.array([0, 1]), np.array([0.0, np.nan]))


@pytest.mark.parametrize("alpha", [0.01, 0.05, 0.2])
def test_conformal_threshold_false_alarm_rate_on_fresh_nominal_scores(alpha):
    rng = np.random.default_rng(1)
    rates = []
    for _ in range(200):
        threshold = conformal_threshold(rng.gamma(2.0, 1.0, 500), alpha).value
        rates.append((rng.gamma(2.0, 1.0, 2000) >= threshold).mean())
    # Split conformal: E[rate] <= alpha and, for continuous scores, >= alpha - 1 / (n + 1).
    assert alpha - 1 / 501 - 0.005 <= np.mean(rates) <= alpha + 0.005


def test_conformal_threshold_uses_the_ge_rule_consistently():
    scores = np.arange(1.0, 100.0)  # 99 scores
    result = conformal_threshold(scores, 0.1)  # rank ceil(100 * 0.9) = 90 -> score 90
    assert 90.0 < result.value < 90.0 + 1e-9
    assert (scores >= result.value).sum() == 9


def test_conformal_threshold_refuses_rates_the_data_cannot_certify():
    with pytest.raises(ValueError, match="cannot certify"):
        conformal_threshold(np.arange(50.0), 0.01)
    with pytest.raises(ValueError, match="empty|no scores"):
        conformal_threshold(np.array([]), 0.1)


def correlated_episodes(rng, n_episodes, length=30):
    """Nominal episodes whose frames share an episode-level offset, as a policy's unusual pass does."""
    offsets = rng.exponential(1.0, n_episodes)
    scores = np.concatenate([o + rng.normal(0, 0.3, length) for o in offsets])
    return scores, np.repeat(np.arange(n_episodes), length)


def test_debounced_peak_is_where_the_n_of_m_alarm_starts_to_fire():
    rng = np.random.default_rng(0)
    scores, episodes = correlated_episodes(rng, 20, length=7)
    peaks = debounced_peaks(scores, episodes, n=2, m=3)
    for ep, peak in enumerate(peaks):
        ep_scores = scores[episodes == ep]
        for threshold in np.quantile(scores, np.linspace(0, 1, 25)):
            assert debounced_alarms(ep_scores, threshold, 2, 3).any() == (peak >= threshold)
    assert debounced_peaks(np.array([5.0]), np.array([0]), n=2, m=3)[0] == -np.inf  # one frame cannot alarm


@pytest.mark.parametrize("rate", [0.05, 0.1])
def test_rollout_conformal_threshold_bounds_the_share_of_nominal_episodes_with_an_alarm(rate):
    rng = np.random.default_rng(1)
    calibration, calibration_eps = correlated_episodes(rng, 400)
    result = rollout_conformal_threshold(calibration, calibration_eps, rate, n=2, m=3)
    fresh, fresh_eps = correlated_episodes(rng, 2000)
    fired = np.mean([debounced_alarms(fresh[fresh_eps == e], result.value, 2, 3).any() for e in range(2000)])
    assert fired <= rate + 0.02 and fired >= rate - 0.03
    # A per-frame quantile at the same rate lets more nominal episodes alarm than the rate says.
    per_frame = conformal_threshold(calibration, rate).value
    assert np.mean([debounced_alarms(fresh[fresh_eps == e], per_frame, 2, 3).any() for e in range(2000)]) > rate + 0.025


def test_rollout_conformal_threshold_refuses_rates_the_episodes_cannot_certify():
    scores, episodes = correlated_episodes(np.random.default_rng(2), 10)
    with pytest.raises(ValueError, match="10 calibration episodes cannot certify"):
        rollout_conformal_threshold(scores, episodes, 0.05, n=2, m=3)


def still_starts_then_motion(rng, n_episodes, length=20):
    """Per episode a still first frame (low, tight scores), then frames in motion (higher, wider)."""
    scores = np.concatenate([np.r_[rng.normal(1.0, 0.05), rng.normal(2.0, 0.5, length - 1)] for _ in range(n_episodes)])
    return scores, np.repeat(np.arange(n_episodes), length), np.tile(np.arange(length), n_episodes)


@pytest.mark.parametrize("rate", [0.05, 0.1])
def test_start_threshold_bounds_the_share_of_nominal_episodes_whose_first_frame_alarms(rate):
    rng = np.random.default_rng(3)
    result = start_conformal_threshold(*still_starts_then_motion(rng, 400), rate)
    fresh, _, frame_index = still_starts_then_motion(rng, 4000)
    assert rate - 0.02 <= np.mean(fresh[frame_index == 0] >= result.value) <= rate + 0.02
    # Calibrated on first frames only: far below the all-frames quantile at the same rate, which the
    # frames in motion set and which would let nearly every anomalous start through.
    assert result.value < 1.2 < conformal_threshold(fresh, rate).value
    assert result.method == "conformal_start" and result.params["n_episodes"] == 400


def test_start_threshold_refuses_too_few_episodes_and_episodes_without_a_first_frame():
    scores, episodes, frames = still_starts_then_motion(np.random.default_rng(4), 10)
    with pytest.raises(ValueError, match="10 calibration episodes cannot certify a start false-alarm rate"):
        start_conformal_threshold(scores, episodes, frames, 0.05)
    with pytest.raises(ValueError, match="have no frame 0"):
        start_conformal_threshold(scores[1:], episodes[1:], frames[1:], 0.2)


def test_reported_false_alarm_rates_apply_the_run_time_rule_to_float32_scores():
    # Detectors score in float32 while the layer compares Python floats; a float32 comparison would round
    # a threshold that sits just above a calibration score back onto it and count that score as an alarm.
    n_episodes, length = 40, 10
    scores = np.random.default_rng(5).random(n_episodes * length).astype(np.float32)
    calibration = FrameSet(np.zeros((scores.size, 1, 1, 3), np.uint8), np.repeat(np.arange(n_episodes), length),
                           np.tile(np.arange(length), n_episodes), None, None, [])
    metrics = calibrate({"calibration": scores, "val_fit": None, "val_test": None}, ThresholdConfig(method="conformal"),
                        SplitFrames(calibration, calibration, None, None)).metrics
    conformal, start = metrics["candidates"]["conformal"], metrics["candidates"]["start"]
    assert metrics["calibration_frames"]["false_alarm_rate"] == conformal["stats"]["empirical_false_alarm_rate"]
    assert metrics["start_check"]["calibration_false_alarm_rate"] == start["stats"]["empirical_start_false_alarm_rate"]
