"""What a sharpness member adds to a trained multi-member detector, measured without retraining the rest.

    uv run python eval/sharpness_member.py --detector_path=outputs/detector_act_state \
        --rollouts_root=outputs/safety_eval_act/nominal_rollouts --output=OUT.json

Fits `SharpnessDetector` on the detector's bank frames of `--camera` (every frame of `--dataset_root`, and
the successful rollouts that its report does not name as calibration episodes), or takes the detector's own
sharpness member if it was trained with one (then "without" leaves it out), then calibrates it and
the combination as `safety-train-detector --sharpness.camera_key=CAMERA` does: the member's unit is its
conformal quantile on the calibration frames, the combined threshold the conformal quantile of the
combined calibration scores, and the max-F1 threshold is fit on `--val_root`. Every member is scored
through the same `score_views` the safety layer calls. Reports, with and without the member, frame AUROC,
F1 at the max-F1 threshold, precision / recall / F1 at the conformal one, rollout TPR on the test
episodes and TNR on the calibration episodes, and recall per anomaly type.
"""

import json
from pathlib import Path

import numpy as np
import torch
from emit import emit
from member_scores import detector_and_calibration, labelled_scores, rescoring_parser

from safety_layer.detector.data import load_frames
from safety_layer.detector.metrics import frame_metrics, per_type_metrics, rollout_metrics
from safety_layer.detector.multi import combined_score, sharpness_member_name
from safety_layer.detector.sharpness import SharpnessDetector
from safety_layer.detector.threshold import conformal_threshold, max_f1_threshold


def bank_frames(detector_path: Path, dataset_root: Path, rollouts_root: Path, camera: str) -> np.ndarray:
    """The camera's frames of the detector's bank: the nominal dataset and the non-calibration rollouts."""
    calibration = set(json.loads((detector_path / "report.json").read_text())["splits"]["calibration_episodes"])
    rollouts = load_frames("local/rollouts", rollouts_root, camera, progress=False)
    bank_rollouts = [e for e in rollouts.successful_episodes() if e not in calibration]
    nominal = load_frames("local/nominal", dataset_root, camera, progress=False)
    return np.concatenate([nominal.frames, rollouts.select_episodes(bank_rollouts).frames])


def main() -> None:
    parser = rescoring_parser(__doc__, val=True)
    parser.add_argument("--dataset_root", type=Path, default=Path("datasets/bowl_expert"))
    parser.add_argument("--camera", default="observation.images.wrist")
    parser.add_argument("--member_false_alarm_rates", type=float, nargs="+", default=[0.01, 0.001],
                        help="the member's unit is its conformal quantile at each of these rates in turn "
                             "(safety-train-detector --sharpness.false_alarm_rate)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    det, calibration, calibration_episodes = detector_and_calibration(args.detector_path, args.rollouts_root,
                                                                      "no combination to add a member to")
    name = sharpness_member_name(args.camera)
    if name in det.members:  # trained with --sharpness.camera_key: "without" leaves its own member out
        sharpness = det.members.pop(name)
        calibration.pop(name)
    else:
        member = det.members[args.camera]
        sharpness = SharpnessDetector.fit(bank_frames(args.detector_path, args.dataset_root, args.rollouts_root,
                                                      args.camera),
                                          camera_key=args.camera, frame_hw=member.frame_hw, roi=member.roi)
    episodes = sorted(set(calibration_episodes.tolist()))
    calibration_frames = load_frames("local/calibration", args.rollouts_root, args.camera, episodes=episodes,
                                     progress=False).frames
    raw = sharpness.score(calibration_frames)
    splits, raw_member = {}, {}
    for split, root in (("val", args.val_root), ("test", args.test_root)):
        splits[split] = labelled_scores(det, root)
        raw_member[split] = sharpness.score(load_frames("local/labelled", root, args.camera, progress=False).frames)
    normalizers = {rate: conformal_threshold(raw, rate).value for rate in args.member_false_alarm_rates}
    variants = {"without": ({}, calibration)}
    variants.update({f"with_sharpness_at_{rate}": ({name: unit}, {**calibration, name: raw / unit})
                     for rate, unit in normalizers.items()})
    n, m = det.debounce_n, det.debounce_m
    results = {}
    for variant, (unit, members) in variants.items():
        nominal = combined_score(members)
        threshold = conformal_threshold(nominal, args.false_alarm_rate).value
        (val, val_frames), (test, test_frames) = splits["val"], splits["test"]
        val_scores, test_scores = (combined_score({**scores, **{k: raw_member[split] / u for k, u in unit.items()}})
                                   for split, scores in (("val", val), ("test", test)))
        max_f1 = max_f1_threshold(val_frames.anomaly, val_scores).value
        by_type = per_type_metrics(test_frames.anomaly, test_frames.anomaly_type, test_scores, threshold,
                                   test_frames.type_name)
        results[variant] = {
            "conformal_threshold": threshold, "max_f1_threshold": max_f1,
            "frames_at_max_f1": frame_metrics(test_frames.anomaly, test_scores, max_f1),
            "frames": frame_metrics(test_frames.anomaly, test_scores, threshold),
            "rollouts": rollout_metrics(test_frames.episode_index, test_frames.anomaly, test_scores, threshold, n, m),
            "nominal_rollouts": rollout_metrics(calibration_episodes, None, nominal, threshold, n, m),
            "by_type": {t: {k: v.get(k) for k in ("auroc_vs_nominal", "recall")}
                        for t, v in by_type.items() if t != "none"}}
    emit({"detector": str(args.detector_path), "test": str(args.test_root), "member": name,
          "member_normalizers": normalizers, "n_calibration_frames": int(len(raw)),
          "member_calibration_max": float(raw.max()),
          "false_alarm_rate": args.false_alarm_rate, "results": results}, args.output)


if __name__ == "__main__":
    main()
