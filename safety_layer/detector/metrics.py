"""Frame-level and rollout-level detector metrics (what the paper reports, and what the field reports)."""

import numpy as np
from sklearn.metrics import average_precision_score, roc_auc_score

from safety_layer.detector.debounce import NofMDebounce


def frame_metrics(labels: np.ndarray, scores: np.ndarray, threshold: float) -> dict:
    """Precision, recall, F1, AUROC and AP of per-frame decisions `score >= threshold`."""
    labels = np.asarray(labels, bool)
    pred = np.asarray(scores) >= threshold
    tp, fp, fn = int((pred & labels).sum()), int((pred & ~labels).sum()), int((~pred & labels).sum())
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    both = labels.any() and (~labels).any()
    return {
        "n_frames": int(labels.size), "n_anomalous": int(labels.sum()),
        "precision": precision, "recall": recall,
        "f1": 2 * precision * recall / (precision + recall) if precision + recall else 0.0,
        "false_positive_rate": fp / int((~labels).sum()) if (~labels).any() else float("nan"),
        "auroc": float(roc_auc_score(labels, scores)) if both else float("nan"),
        "average_precision": float(average_precision_score(labels, scores)) if both else float("nan"),
    }


def debounced_alarms(scores: np.ndarray, threshold: float, n: int, m: int) -> np.ndarray:
    """Alarm state per frame of one episode after the N-of-M debounce, as the run-time layer sees it."""
    debounce = NofMDebounce(n, m)
    return np.array([debounce.update(s >= threshold) for s in scores], dtype=bool)


def rollout_metrics(
    episode_index: np.ndarray, labels: np.ndarray | None, scores: np.ndarray, threshold: float, n: int, m: int
) -> dict:
    """Per-rollout TPR / TNR and detection delay (frames from the anomaly's onset to the first alarm).

    An anomalous rollout counts as detected if the debounced alarm fires at or after onset; a
    nominal rollout counts as a true negative if it never fires. Frames must be in time order.
    """
    detected, delays, negatives_clean, early_alarms = [], [], [], 0
    for ep in np.unique(episode_index):
        rows = episode_index == ep
        alarms = debounced_alarms(scores[rows], threshold, n, m)
        ep_labels = np.zeros(rows.sum(), bool) if labels is None else labels[rows]
        if ep_labels.any():
            onset = int(np.argmax(ep_labels))
            early_alarms += int(alarms[:onset].any())
            after = np.flatnonzero(alarms[onset:])
            detected.append(after.size > 0)
            if after.size:
                delays.append(int(after[0]))
        else:
            negatives_clean.append(not alarms.any())
    return {
        "n_anomalous_rollouts": len(detected), "n_nominal_rollouts": len(negatives_clean),
        "tpr": float(np.mean(detected)) if detected else float("nan"),
        "tnr": float(np.mean(negatives_clean)) if negatives_clean else float("nan"),
        "median_delay_frames": float(np.median(delays)) if delays else float("nan"),
        "mean_delay_frames": float(np.mean(delays)) if delays else float("nan"),
        "anomalous_rollouts_with_alarm_before_onset": early_alarms,
    }


def per_type_metrics(labels, anomaly_type, scores, threshold, type_name) -> dict:
    """Recall on each anomaly type's frames (and the nominal frames' false-positive rate)."""
    out = {}
    nominal = ~np.asarray(labels, bool)
    if nominal.any():
        out["none"] = {"n_frames": int(nominal.sum()), "false_positive_rate": float((scores[nominal] >= threshold).mean())}
    for type_id in np.unique(anomaly_type[~nominal]):
        rows = (~nominal) & (anomaly_type == type_id)
        other = rows | nominal
        out[type_name(int(type_id))] = {
            "n_frames": int(rows.sum()),
            "recall": float((scores[rows] >= threshold).mean()),
            "auroc_vs_nominal": float(roc_auc_score(labels[other], scores[other])) if nominal.any() else float("nan"),
            "median_score": float(np.median(scores[rows])),
        }
    return out
