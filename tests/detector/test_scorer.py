"""AnomalyScorer: every kind of detector the layer may be given implements the one interface, with keys
and thresholds that agree with what it scores; an implementation missing a method cannot be built."""

import numpy as np
import pytest
import torch
from detector_kit import make_detector

from safety_layer import MultiCameraDetector, load_detector
from safety_layer.detector.backbone import build_backbone, feature_dim
from safety_layer.detector.bank import MemoryBank
from safety_layer.detector.debounce import NofMDebounce
from safety_layer.detector.detector import DetectorMember
from safety_layer.detector.motion import MotionDetector, lagged_differences
from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.detector.sharpness import SharpnessDetector
from safety_layer.detector.worker import DetectorProcess

WRIST, SCENE, STATE = "observation.images.wrist", "observation.images.scene", "observation.state"
CANDIDATES = {"candidates": {"conformal": {"value": 1.0}, "start": {"value": 0.8}}}


@pytest.fixture(scope="module")
def members(synth_frames):
    """One member of each kind: a frame member, a state-conditioned temporal member, a sharpness member."""
    bank, _, _ = synth_frames
    frame = make_detector(bank, camera_key=WRIST, threshold_info=CANDIDATES)
    torch.manual_seed(0)
    motion = MotionDetector(build_backbone("resnet18", "random", feature_layer="layer2"),
                            MemoryBank.from_raw_features(torch.zeros(2, feature_dim("resnet18", "layer2") + 2)),
                            lag=2, state_key=STATE, state_indices=[0], arch="resnet18", camera_key=SCENE,
                            frame_hw=bank.shape[1:3], image_size=64, threshold=2.0)
    episode = np.zeros(len(bank), int)
    differences = motion.features(lagged_differences(bank, episode, np.arange(len(bank)), 2))
    motion.bank = MemoryBank.from_raw_features(torch.cat([differences, torch.randn(len(bank), 2)], 1))
    sharpness = SharpnessDetector.fit(bank, camera_key=WRIST, frame_hw=bank.shape[1:3], threshold=3.0)
    return {WRIST: frame, f"{SCENE}_motion": motion, f"{WRIST}_sharpness": sharpness}


@pytest.fixture(scope="module")
def multi(members):
    return MultiCameraDetector(members, dict.fromkeys(members, 1.0), threshold=1.0, threshold_info=CANDIDATES,
                               debounce_n=2, debounce_m=3)


def _views(synth_frames, n: int = 1) -> dict:
    _, nominal, _ = synth_frames
    return {WRIST: nominal[:n], SCENE: nominal[1 : n + 1], STATE: np.zeros((n, 3))}


def _check(det: AnomalyScorer, views: dict, names: set[str]) -> None:
    """The interface's promises: it scores the views of its keys into one finite score per member and frame."""
    assert isinstance(det, AnomalyScorer)
    assert set(det.camera_keys) | set(det.state_keys) <= set(views)
    assert set(det.history_keys) <= set(det.camera_keys) | set(det.state_keys)
    assert isinstance(det.threshold, float) and np.isfinite(det.threshold)
    det.reset()
    scores = det.score_views({k: views[k] for k in (*det.camera_keys, *det.state_keys)})
    assert set(scores) == names
    assert all(s.shape == (1,) and np.isfinite(s).all() for s in scores.values())
    det.observe({k: views[k] for k in det.history_keys})
    debouncer = det.make_debouncer()
    assert 1 <= debouncer.n <= debouncer.m


def test_every_member_kind_is_an_anomaly_scorer_with_consistent_keys(members, synth_frames):
    views = _views(synth_frames)
    frame, motion, sharpness = members.values()
    for member in members.values():
        assert isinstance(member, DetectorMember)
        _check(member, views, {member.camera_key})
    assert (frame.history_keys, frame.state_keys) == ((), ())
    assert motion.state_keys == (STATE,) and motion.history_keys == (SCENE, STATE)
    assert (frame.threshold, motion.threshold, sharpness.threshold) == (1.0, 2.0, 3.0)
    assert frame.start_threshold == 0.8 and motion.start_threshold is None


def test_a_multi_camera_detector_is_an_anomaly_scorer_over_its_members_keys(multi, synth_frames):
    _check(multi, _views(synth_frames), set(multi.members))
    assert multi.camera_keys == (WRIST, SCENE) and multi.state_keys == (STATE,)
    assert multi.history_keys == (SCENE, STATE) and multi.start_threshold == 0.8
    multi.use_threshold("start")
    assert multi.threshold == 0.8
    multi.use_threshold("conformal")


def test_a_worker_process_is_an_anomaly_scorer_that_reports_its_detectors_keys_and_thresholds(
        multi, synth_frames, tmp_path):
    multi.save_pretrained(tmp_path / "det")
    local = load_detector(tmp_path / "det")
    with DetectorProcess(tmp_path / "det") as worker:
        _check(worker, _views(synth_frames), set(multi.members))
        for key in ("camera_keys", "state_keys", "history_keys", "threshold", "start_threshold"):
            assert getattr(worker, key) == getattr(local, key), key


def test_an_implementation_missing_a_method_cannot_be_built():
    class NoObserve(AnomalyScorer):
        camera_keys = state_keys = history_keys = ()
        threshold, start_threshold = 1.0, None

        def score_views(self, views):
            return {}

        def make_debouncer(self):
            return NofMDebounce(1, 1)

        def reset(self):
            pass

    with pytest.raises(TypeError, match="abstract method.*observe"):
        NoObserve()

    class NoScore(DetectorMember):
        kind, camera_key = "frame", WRIST

    with pytest.raises(TypeError, match="abstract method.*score"):
        NoScore()
