"""How a multi-member detector's false-alarm budget is shared among its members, chosen on labelled data.

    uv run python eval/member_budget_split.py --detector_path=outputs/detector_octo \
        --rollouts_root=outputs/safety_eval_octo/nominal_rollouts --output=OUT.json

The shipped rule divides each member's score by its own 1 % calibration quantile and raises the alarm on
the largest ratio, at the combined score's 1 % quantile. Here every member's normalizer is set at its own
quantile level instead (each of `--levels`, every combination), the combined threshold stays at
`--false_alarm_rate` of the calibration frames, and the combination with the best frame recall on the
validation episodes is reported on the test episodes beside the shipped one, with recall per type.
"""

import itertools

import numpy as np
import torch
from emit import emit
from member_scores import detector_and_calibration, labelled_scores, rescoring_parser

from safety_layer.detector.metrics import frame_metrics, per_type_metrics


def combine(scores: dict[str, np.ndarray], calibration: dict[str, np.ndarray], levels: dict[str, float]) -> np.ndarray:
    """The largest of each member's score over its calibration quantile at 1 - level."""
    return np.max([scores[m] / np.quantile(calibration[m], 1 - levels[m]) for m in levels], axis=0)


def main() -> None:
    parser = rescoring_parser(__doc__, val=True)
    parser.add_argument("--levels", type=float, nargs="+", default=[0.002, 0.005, 0.01, 0.02, 0.05])
    args = parser.parse_args()
    torch.set_num_threads(1)
    det, calibration, _ = detector_and_calibration(args.detector_path, args.rollouts_root, "no budget to share")
    labelled = {split: labelled_scores(det, root) for split, root in (("val", args.val_root), ("test", args.test_root))}

    def evaluate(levels: dict[str, float], split: str) -> tuple[dict, float]:
        threshold = float(np.quantile(combine(calibration, calibration, levels), 1 - args.false_alarm_rate))
        scores, frames = labelled[split]
        return frame_metrics(frames.anomaly, combine(scores, calibration, levels), threshold), threshold

    members = list(calibration)
    candidates = [dict(zip(members, combo, strict=True)) for combo in itertools.product(args.levels, repeat=len(members))]
    best = max(candidates, key=lambda levels: evaluate(levels, "val")[0]["recall"])
    shipped = {m: args.false_alarm_rate for m in members}
    results = {}
    for name, levels in (("shipped", shipped), ("best_on_val", best)):
        metrics, threshold = evaluate(levels, "test")
        scores, frames = labelled["test"]
        by_type = per_type_metrics(frames.anomaly, frames.anomaly_type, combine(scores, calibration, levels),
                                   threshold, frames.type_name)
        results[name] = {"levels": levels, "val": evaluate(levels, "val")[0], "test": metrics,
                         "test_recall_by_type": {t: m["recall"] for t, m in by_type.items() if t != "none"}}
    emit({"detector": str(args.detector_path), "false_alarm_rate": args.false_alarm_rate, "results": results},
         args.output)


if __name__ == "__main__":
    main()
