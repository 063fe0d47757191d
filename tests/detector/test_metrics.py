import numpy as np
import pytest

from safety_layer.detector.metrics import debounced_alarms, frame_metrics, per_type_metrics, rollout_metrics


def test_frame_metrics_at_a_threshold():
    labels = np.array([0, 0, 0, 1, 1, 1], bool)
    scores = np.array([1.0, 2.0, 5.0, 4.0, 6.0, 7.0])
    m = frame_metrics(labels, scores, threshold=4.0)
    assert m["recall"] == 1.0 and m["precision"] == pytest.approx(3 / 4)
    assert m["false_positive_rate"] == pytest.approx(1 / 3)
    assert m["auroc"] == pytest.approx(8 / 9)


def test_debounce_and_rollout_delay_and_tnr():
    # Episode 0: anomaly from frame 3; 2-of-3 debounce fires at frame 4 -> delay 1.
    # Episode 1: nominal with one isolated spike -> no alarm (a true negative thanks to the debounce).
    # Episode 2: anomalous but never over threshold -> missed.
    episode = np.repeat([0, 1, 2], 6)
    labels = np.array([0, 0, 0, 1, 1, 1] + [0] * 6 + [0, 0, 1, 1, 1, 1], bool)
    scores = np.array([0, 0, 0, 9, 9, 9] + [0, 9, 0, 0, 0, 0] + [0] * 6, float)
    assert debounced_alarms(scores[:6], 5.0, 2, 3).tolist() == [False] * 4 + [True, True]
    m = rollout_metrics(episode, labels, scores, threshold=5.0, n=2, m=3)
    assert m["n_anomalous_rollouts"] == 2 and m["n_nominal_rollouts"] == 1
    assert m["tpr"] == 0.5 and m["tnr"] == 1.0 and m["median_delay_frames"] == 1.0
    single = rollout_metrics(episode, labels, scores, threshold=5.0, n=1, m=1)
    assert single["tnr"] == 0.0 and single["median_delay_frames"] == 0.0


def test_per_type_breakdown_names_types():
    labels = np.array([0, 0, 1, 1, 1], bool)
    types = np.array([0, 0, 1, 2, 2])
    scores = np.array([0.0, 1.0, 5.0, 0.5, 6.0])
    out = per_type_metrics(labels, types, scores, 2.0, lambda t: ["covered", "blur"][t - 1])
    assert set(out) == {"none", "covered", "blur"}
    assert out["covered"]["recall"] == 1.0 and out["blur"]["recall"] == 0.5
    assert out["none"]["false_positive_rate"] == 0.0
