"""How a multi-member detector's members could be combined, compared on held-out labelled frames.

    uv run python eval/combination_rules.py --detector_path=outputs/detector_octo_motion_start \
        --rollouts_root=outputs/safety_eval_octo/nominal_rollouts --output=OUT.json

Scores the detector's held-out nominal calibration episodes (named in its report) and a labelled test
set with every member, through the same `score_views` the safety layer calls, then combines the members
by each rule, sets each rule's split-conformal threshold at `--false_alarm_rate` on the calibration
frames, and reports frame AUROC, precision / recall / F1 and false-positive rate at that threshold, the
debounced per-rollout TPR on the test episodes and TNR on the calibration episodes (in-sample, as the
trainer's report gives it), and AUROC and recall per anomaly type:

- `max_normalized`: the default combination (`max_ratio`), the largest of score / member normalizer (the
  member's 1 % quantile);
- `min_p`: the smallest conformal p-value, each member's score ranked among its own calibration scores,
  so every member is in the same units over its whole range, not only at one quantile
  (`safety-train-detector --combination=min_p` ships it);
- `rank_ratio`: `min_p`'s rank below each member's normalizer (rescaled to [0, 1)), the ratio from it
  on (`--combination=rank_ratio`, safety_layer/configs/detector/cpu-small.yaml's choice);
- `sum_normalized`: the sum of the normalised scores.
"""

import numpy as np
import torch
from emit import emit
from member_scores import detector_and_calibration, labelled_scores, rescoring_parser

from safety_layer.detector.metrics import frame_metrics, per_type_metrics, rollout_metrics
from safety_layer.detector.multi import combined_score, member_units
from safety_layer.detector.threshold import conformal_threshold


def combine(rule: str, scores: dict[str, np.ndarray], calibration: dict[str, np.ndarray]) -> np.ndarray:
    if rule == "max_normalized":
        return combined_score(scores)
    if rule == "sum_normalized":
        return np.stack(list(scores.values())).sum(axis=0)
    if rule in ("min_p", "rank_ratio"):  # the scores are already score / normalizer: a unit of 1
        return combined_score(member_units(scores, rule, dict.fromkeys(scores, 1.0), calibration))
    raise ValueError(f"unknown rule {rule!r}")


RULES = ("max_normalized", "min_p", "rank_ratio", "sum_normalized")


def main() -> None:
    args = rescoring_parser(__doc__, val=False).parse_args()
    torch.set_num_threads(1)
    det, calibration, calibration_episodes = detector_and_calibration(args.detector_path, args.rollouts_root,
                                                                      "nothing to combine")
    test, labelled = labelled_scores(det, args.test_root)
    n, m = det.debounce_n, det.debounce_m
    results = {}
    for rule in RULES:
        nominal = combine(rule, calibration, calibration)
        threshold = conformal_threshold(nominal, args.false_alarm_rate).value
        scores = combine(rule, test, calibration)
        by_type = per_type_metrics(labelled.anomaly, labelled.anomaly_type, scores, threshold, labelled.type_name)
        results[rule] = {"threshold": threshold, "frames": frame_metrics(labelled.anomaly, scores, threshold),
                         "rollouts": rollout_metrics(labelled.episode_index, labelled.anomaly, scores, threshold, n, m),
                         "nominal_rollouts": rollout_metrics(calibration_episodes, None, nominal, threshold, n, m),
                         "by_type": {t: {k: m.get(k) for k in ("auroc_vs_nominal", "recall")}
                                     for t, m in by_type.items() if t != "none"}}
    emit({"detector": str(args.detector_path), "test": str(args.test_root), "n_calibration_frames":
          int(len(next(iter(calibration.values())))), "false_alarm_rate": args.false_alarm_rate, "rules": results},
         args.output)


if __name__ == "__main__":
    main()
