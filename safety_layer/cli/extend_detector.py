"""`safety-extend-detector`: add the nominal frames of a labelled LeRobot dataset (e.g. guarded rollouts,
`eval/record_guarded.py`) to a trained detector's memory banks, keeping its backbones and thresholds.

    uv run safety-extend-detector --detector.path=DET --dataset.repo_id=local/NAME --dataset.root=DIR \
        --output_dir=OUT [--frames=after_anomaly] [--exclude_types='[bowl_moved]'] \
        [--check.root=NOMINAL --check.episodes='[...]'] [--test.root=LABELLED] [--compare_with=FIRST_DET]

The thresholds were calibrated on the old banks. Give `--check` (nominal episodes the detector never
stored, e.g. its calibration episodes, listed in its report.json) to measure the false-alarm rate at
the operating point with both banks, and `--test` (labelled held-out episodes) for the frame metrics
with both; both land in OUT/extension.json. The artifact lists every extension it went through under
`extensions` in its config.
"""

import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path

import draccus
import numpy as np

from safety_layer.cli.input_errors import one_line_input_errors
from safety_layer.detector.data import STATE_KEY, FrameSet, load_frames, require_local_dataset
from safety_layer.detector.detector import AnomalyDetector, DetectorMember
from safety_layer.detector.extend import (
    FRAME_SELECTIONS,
    extend_bank,
    member_features,
    without_episodes_of_types,
)
from safety_layer.detector.metrics import frame_metrics, rollout_metrics
from safety_layer.detector.multi import (
    MultiCameraDetector,
    combined_score,
    load_detector,
    member_name,
    score_episodes,
)
from safety_layer.detector.scorer import CalibratedScorer
from safety_layer.detector.train_config import DatasetSpec
from safety_layer.labels import ANOMALY_KEY

log = logging.getLogger(__name__)


@dataclass
class DetectorPath:
    path: str | None = None
    # The operating point the checks use: a stored one ("conformal", "max_f1", ...) or a score.
    threshold: str = "conformal"


@dataclass
class ExtendDetectorConfig:
    detector: DetectorPath = field(default_factory=DetectorPath)
    # Labelled frames to add (per-frame anomaly labels, safety_layer.labels.ANOMALY_KEY; false = nominal).
    dataset: DatasetSpec = field(default_factory=DatasetSpec)
    # `nominal`: every frame labelled nominal; `after_anomaly`: only those after an anomaly in their episode.
    frames: str = "after_anomaly"
    # Leave out the episodes of these anomaly types, e.g. those that leave the scene changed.
    exclude_types: list[str] = field(default_factory=list)
    # Nominal episodes for the false-alarm rate with the old and the new banks.
    check: DatasetSpec = field(default_factory=DatasetSpec)
    # Labelled held-out episodes for the frame metrics with the old and the new banks.
    test: DatasetSpec = field(default_factory=DatasetSpec)
    # The detector the checks call "old" (default: --detector.path); after chained extensions, the one
    # before the first.
    compare_with: str | None = None
    output_dir: str = "outputs/detector_extended"
    progress: bool = True


def _members(det: DetectorMember | MultiCameraDetector) -> dict[str, DetectorMember]:
    return det.members if isinstance(det, MultiCameraDetector) else {member_name(det): det}


def _camera_frames(spec: DatasetSpec, det: CalibratedScorer, progress: bool) -> dict[str, FrameSet]:
    """Each camera's frames of `det` in `spec`, with the state its temporal member may be conditioned on."""
    state_key = next(iter(det.state_keys), STATE_KEY)
    return {camera: load_frames(spec.repo_id or "local/frames", spec.root, camera, spec.episodes, spec.video_backend,
                                progress, state_key) for camera in det.camera_keys}


def _scores(det: CalibratedScorer, frames: dict[str, FrameSet]) -> np.ndarray:
    return combined_score(score_episodes(det, frames))


def _false_alarms(det: CalibratedScorer, frames: dict[str, FrameSet]) -> dict:
    """Frame false-alarm rate and the share of episodes with a debounced alarm, on nominal episodes."""
    scores, episode_index = _scores(det, frames), next(iter(frames.values())).episode_index
    debounce = det.make_debouncer()
    rollouts = rollout_metrics(episode_index, None, scores, det.threshold, debounce.n, debounce.m)
    return {"n_frames": int(scores.size), "frame_false_alarm_rate": float(np.mean(scores >= det.threshold)),
            "n_episodes": rollouts["n_nominal_rollouts"], "episode_alarm_rate": 1.0 - rollouts["tnr"]}


def check_inputs(cfg: ExtendDetectorConfig) -> None:
    """What can be checked before anything is loaded; each error names its flag."""
    if cfg.detector.path is None:
        raise ValueError("give the detector to extend: --detector.path=DIR (written by safety-train-detector)")
    if not (cfg.dataset.repo_id or cfg.dataset.root):
        raise ValueError("give the labelled frames to add: --dataset.repo_id=local/NAME --dataset.root=DIR")
    if cfg.frames not in FRAME_SELECTIONS:
        raise ValueError(f"--frames={cfg.frames}: choose one of {FRAME_SELECTIONS}")
    for flag, spec in (("dataset", cfg.dataset), ("check", cfg.check), ("test", cfg.test)):
        if spec.repo_id or spec.root:
            require_local_dataset(spec.root, f"--{flag}.root")
    for flag, path in (("detector.path", cfg.detector.path), ("compare_with", cfg.compare_with)):
        if path is not None and not Path(path).is_dir():
            raise FileNotFoundError(f"--{flag}={path}: no such detector directory (write one with "
                                    "safety-train-detector)")


def extend_detector(cfg: ExtendDetectorConfig) -> dict:
    """Writes the extended detector to `cfg.output_dir`; returns what was added and the checks."""
    check_inputs(cfg)
    old, new = load_detector(cfg.compare_with or cfg.detector.path), load_detector(cfg.detector.path)
    saved_operating_point = new.threshold, new.threshold_info  # the artifact keeps its default
    for det in (old, new):
        det.use_threshold(cfg.detector.threshold)
    added = {camera: without_episodes_of_types(frames, cfg.exclude_types)
             for camera, frames in _camera_frames(cfg.dataset, new, cfg.progress).items()}
    source = {"repo_id": cfg.dataset.repo_id, "root": cfg.dataset.root, "episodes": cfg.dataset.episodes,
              "frames": cfg.frames, "exclude_types": cfg.exclude_types}
    info: dict = {"source": source, "base_detector": str(cfg.detector.path),
                  "checks_compare_with": str(cfg.compare_with or cfg.detector.path), "members": {}}
    for name, member in _members(new).items():
        if not isinstance(member, AnomalyDetector):  # a sharpness member: its nominal statistics are its units, kept
            info["members"][name] = {"kept": f"a {member.kind} member has no memory bank"}
            continue
        features = member_features(member, added[member.camera_key], cfg.frames)
        before = len(member.bank)
        if len(features):
            member.bank = extend_bank(member.bank, features)
        info["members"][name] = {"bank_before": before, "added": len(features), "bank_after": len(member.bank)}
        log.info("%s: %d entries added to the bank's %d", name, len(features), before)
    info["operating_point"] = {"method": cfg.detector.threshold, "threshold": new.threshold}
    if cfg.check.repo_id or cfg.check.root:
        frames = _camera_frames(cfg.check, new, cfg.progress)
        info["check"] = {"old": _false_alarms(old, frames), "new": _false_alarms(new, frames)}
    if cfg.test.repo_id or cfg.test.root:
        frames = _camera_frames(cfg.test, new, cfg.progress)
        labels = next(iter(frames.values())).anomaly
        if labels is None:
            raise ValueError(f"--test {cfg.test.root or cfg.test.repo_id} has no per-frame {ANOMALY_KEY!r} labels")
        info["test"] = {name: frame_metrics(labels, _scores(det, frames), det.threshold)
                        for name, det in (("old", old), ("new", new))}
    new.threshold, new.threshold_info = saved_operating_point
    # Every extension so far, oldest first, so a chained artifact says what its banks hold.
    new.extra = {**new.extra, "extensions": [*new.extra.get("extensions", []), info]}
    out = Path(cfg.output_dir)
    new.save_pretrained(out)
    (out / "extension.json").write_text(json.dumps({"config": asdict(cfg), **info}, indent=2, default=float))
    return info


@draccus.wrap()
def _main(cfg: ExtendDetectorConfig) -> None:
    logging.basicConfig(level=logging.INFO)
    try:
        check_inputs(cfg)  # a bad flag fails in a line, before the detector and the frames are loaded
    except (ValueError, FileNotFoundError) as err:
        raise SystemExit(f"safety-extend-detector: {err}") from None
    info = extend_detector(cfg)
    print(json.dumps(info, indent=2, default=float))
    print(f"extended detector written to {cfg.output_dir}")


def main() -> None:
    with one_line_input_errors("safety-extend-detector"):
        _main()


if __name__ == "__main__":
    main()
