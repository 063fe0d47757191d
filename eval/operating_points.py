"""Conformal operating points of a trained detector at several per-frame false-alarm rates.

    uv run python eval/operating_points.py --detector_path=outputs/detector_octo_2cam \
        --rollouts_root=outputs/safety_eval_octo/nominal_rollouts --rates 0.01 0.02 0.05

Rescores the held-out nominal calibration episodes named in the detector's report (every camera it
judges, any detector kind) and prints, per rate, the split-conformal threshold that training would have
stored for that rate and the share of calibration episodes whose debounced alarm never fires at it.
Pass a threshold to `safety-eval --detector.threshold=VALUE` to deploy that operating point.
"""

import argparse
import json
from pathlib import Path

import torch
from emit import emit

from safety_layer import load_detector
from safety_layer.detector.data import load_frames
from safety_layer.detector.metrics import rollout_metrics
from safety_layer.detector.multi import combined_score, score_episodes
from safety_layer.detector.threshold import conformal_threshold


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detector_path", type=Path, required=True)
    parser.add_argument("--rollouts_root", type=Path, required=True,
                        help="the dataset the detector's calibration episodes come from (its --rollouts.root)")
    parser.add_argument("--rates", type=float, nargs="+", default=[0.01, 0.02, 0.05])
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    det = load_detector(args.detector_path)
    episodes = json.loads((args.detector_path / "report.json").read_text())["splits"]["calibration_episodes"]
    if not episodes:
        raise SystemExit(f"{args.detector_path}'s report names no calibration episodes")
    frames = {key: load_frames("local/calibration", args.rollouts_root, key, episodes=episodes, progress=False)
              for key in det.camera_keys}
    episode_index = next(iter(frames.values())).episode_index
    scores = combined_score(score_episodes(det, frames))
    points = []
    for rate in args.rates:
        threshold = conformal_threshold(scores, rate).value
        tnr = rollout_metrics(episode_index, None, scores, threshold, det.debounce_n, det.debounce_m)["tnr"]
        points.append({"false_alarm_rate": rate, "threshold": threshold, "calibration_rollout_tnr": tnr})
    emit({"detector": str(args.detector_path), "n_frames": int(len(scores)), "n_episodes": len(episodes),
          "operating_points": points}, args.output)


if __name__ == "__main__":
    main()
