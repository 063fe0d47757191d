"""Adding labelled nominal frames to a trained detector's banks (safety-extend-detector)."""

import json

import numpy as np
import pytest
import torch
from detector_kit import make_detector

from safety_layer import MultiCameraDetector, load_detector
from safety_layer.cli.extend_detector import ExtendDetectorConfig, extend_detector
from safety_layer.detector.backbone import build_backbone
from safety_layer.detector.bank import MemoryBank
from safety_layer.detector.data import FrameSet, load_frames
from safety_layer.detector.extend import extend_bank, member_features, nominal_mask, without_episodes_of_types
from safety_layer.detector.motion import MotionDetector, lagged_differences
from safety_layer.detector.multi import sharpness_member_name
from safety_layer.detector.sharpness import SharpnessDetector
from safety_layer.detector.train_config import DatasetSpec

WRIST, SCENE = "observation.images.wrist", "observation.images.scene"


def _labelled(labels_per_episode: list[list[bool]]) -> FrameSet:
    episode = np.concatenate([[e] * len(labels) for e, labels in enumerate(labels_per_episode)])
    frame = np.concatenate([np.arange(len(labels)) for labels in labels_per_episode])
    anomaly = np.concatenate(labels_per_episode).astype(bool)
    return FrameSet(np.zeros((len(anomaly), 8, 8, 3), np.uint8), episode, frame, anomaly, None, [])


def test_nominal_mask_keeps_nominal_frames_whose_history_is_nominal_and_after_an_anomaly_on_request():
    F, T = False, True
    frames = _labelled([[F, F, T, T, F, F, F], [F, F, F]])
    assert nominal_mask(frames).tolist() == [T, T, F, F, T, T, T, T, T, T]
    # A temporal member's feature at a frame spans the 2 before it: both must be nominal.
    assert nominal_mask(frames, history=2).tolist() == [T, T, F, F, F, F, T, T, T, T]
    assert nominal_mask(frames, "after_anomaly").tolist() == [F, F, F, F, T, T, T, F, F, F]
    assert nominal_mask(frames, "after_anomaly", history=2).tolist() == [F, F, F, F, F, F, T, F, F, F]
    unlabelled = FrameSet(frames.frames, frames.episode_index, frames.frame_index, None, None, [])
    with pytest.raises(ValueError, match="no per-frame 'safety.anomaly' labels"):
        nominal_mask(unlabelled)
    with pytest.raises(ValueError, match="unknown frame selection"):
        nominal_mask(frames, "all")


def test_an_extended_bank_takes_the_added_views_as_nominal_in_the_old_units(synth_frames):
    bank_frames, nominal, occluded = synth_frames
    det = make_detector(bank_frames)
    before_nominal, before_occluded = det.score(nominal), det.score(occluded)
    old_bank = det.bank
    det.bank = extend_bank(old_bank, det.features(occluded))
    assert len(det.bank) == len(old_bank) + len(occluded)
    torch.testing.assert_close(det.bank.mean, old_bank.mean)
    torch.testing.assert_close(det.bank.std, old_bank.std)
    # Each added view is now its own nearest entry (0 up to the rounding of the chunked distances).
    assert np.all(det.score(occluded) < 0.01 * before_occluded.min())
    # Nearest-neighbour distances to a larger bank can only shrink.
    assert np.all(det.score(nominal) <= before_nominal + 1e-5)
    with pytest.raises(ValueError, match="the bank holds dimension"):
        extend_bank(old_bank, torch.zeros(3, old_bank.dim + 1))


def test_a_temporal_member_adds_the_differences_of_frames_whose_lag_window_is_nominal(synth_frames):
    bank_frames, _, _ = synth_frames
    torch.manual_seed(0)
    frame_member = make_detector(bank_frames)
    motion = MotionDetector(build_backbone("resnet18", "random"), frame_member.bank, lag=2, arch="resnet18",
                            camera_key=WRIST, frame_hw=bank_frames.shape[1:3], image_size=64)
    F, T = False, True
    frames = _labelled([[F, F, T, F, F, F, F]])
    frames.frames = bank_frames[:7]
    features = member_features(motion, frames, "after_anomaly")
    keep = nominal_mask(frames, "after_anomaly", history=2)
    assert keep.tolist() == [F, F, F, F, F, T, T]
    expected = motion.features(lagged_differences(frames.frames, frames.episode_index, frames.frame_index, 2)[keep])
    torch.testing.assert_close(features, expected)
    # A state-conditioned member adds the robot states at both ends of each of those differences.
    conditioned = MotionDetector(motion.backbone, MemoryBank.from_raw_features(torch.zeros(2, motion.feature_dim + 2)),
                                 lag=2, state_key="observation.state", state_indices=[1], arch="resnet18",
                                 camera_key=WRIST, frame_hw=bank_frames.shape[1:3], image_size=64)
    with pytest.raises(ValueError, match="does not hold"):
        member_features(conditioned, frames, "after_anomaly")
    frames.states = np.stack([np.zeros(7), 10.0 * np.arange(7)], axis=1)  # state[1] of frame t: 10 t
    features = member_features(conditioned, frames, "after_anomaly")
    torch.testing.assert_close(features[:, :-2], expected)
    assert features[:, -2:].tolist() == [[50.0, 30.0], [60.0, 40.0]]  # frames 5 and 6, and 3 and 4


def test_the_command_extends_every_member_and_reports_the_checks_with_both_banks(synth_frames, synth_video_datasets,
                                                                                tmp_path):
    bank_frames, nominal, _ = synth_frames
    nominal_root, val_root = synth_video_datasets
    members = {key: make_detector(bank_frames, camera_key=key) for key in (WRIST, SCENE)}
    normalizers = {key: 1.01 * float(det.score(nominal).max()) for key, det in members.items()}
    # A sharpness member has no bank: it is kept as it is. Its large unit leaves the score to the others.
    sharpness = sharpness_member_name(WRIST)
    members[sharpness] = SharpnessDetector.fit(bank_frames, camera_key=WRIST, frame_hw=bank_frames.shape[1:3])
    normalizers[sharpness] = 1e6
    base = MultiCameraDetector(members, normalizers, threshold=1.0, debounce_n=2, debounce_m=3)
    base.save_pretrained(tmp_path / "det")
    cfg = ExtendDetectorConfig(dataset=DatasetSpec(repo_id="local/val", root=str(val_root)), frames="nominal",
                               check=DatasetSpec(repo_id="local/nominal", root=str(nominal_root)),
                               test=DatasetSpec(repo_id="local/val", root=str(val_root)),
                               output_dir=str(tmp_path / "extended"), progress=False)
    cfg.detector.path, cfg.detector.threshold = str(tmp_path / "det"), "1.0"
    info = extend_detector(cfg)

    added = load_frames("local/val", val_root, WRIST, progress=False)
    n_nominal = int((~added.anomaly).sum())
    assert 0 < n_nominal < len(added)
    for key in (WRIST, SCENE):
        assert info["members"][key] == {"bank_before": len(bank_frames), "added": n_nominal,
                                        "bank_after": len(bank_frames) + n_nominal}
    assert info["members"][sharpness] == {"kept": "a sharpness member has no memory bank"}
    extended = load_detector(tmp_path / "extended")
    np.testing.assert_array_equal(extended.members[sharpness].mean, members[sharpness].mean)
    assert extended.threshold == base.threshold and extended.normalizers == base.normalizers
    views = {key: load_frames("local/val", val_root, key, progress=False).frames[~added.anomaly] for key in (WRIST, SCENE)}
    np.testing.assert_allclose(extended.score(views), 0.0, atol=1e-2)
    stored = json.loads((tmp_path / "extended" / "multi_camera.json").read_text())
    assert [e["members"][WRIST]["added"] for e in stored["extensions"]] == [n_nominal]
    written = json.loads((tmp_path / "extended" / "extension.json").read_text())
    for check in ("check", "test"):
        assert set(written[check]) == {"old", "new"}
    # The added frames are the test set's nominal ones: with them in the bank none is flagged.
    assert written["test"]["new"]["false_positive_rate"] == 0.0
    assert written["check"]["new"]["frame_false_alarm_rate"] <= written["check"]["old"]["frame_false_alarm_rate"]


def test_the_command_names_what_is_missing(synth_video_datasets, tmp_path):
    with pytest.raises(ValueError, match="--detector.path=DIR"):
        extend_detector(ExtendDetectorConfig())
    cfg = ExtendDetectorConfig(output_dir=str(tmp_path))
    cfg.detector.path = str(tmp_path)
    with pytest.raises(ValueError, match="--dataset.repo_id=local/NAME"):
        extend_detector(cfg)
    nominal, _ = synth_video_datasets
    for flag in ("dataset", "check", "test"):
        spec = ExtendDetectorConfig(output_dir=str(tmp_path), dataset=DatasetSpec(root=str(nominal)))
        spec.detector.path = str(tmp_path)
        setattr(spec, flag, DatasetSpec(repo_id="local/gone", root=str(tmp_path / "gone")))
        with pytest.raises(FileNotFoundError, match=f"--{flag}.root={tmp_path / 'gone'}: no such directory"):
            extend_detector(spec)
    cfg.dataset = DatasetSpec(repo_id="local/x")
    with pytest.raises(ValueError, match="give --dataset.root=DIR"):
        extend_detector(cfg)
    cfg.dataset, cfg.detector.path = DatasetSpec(root=str(nominal)), str(tmp_path / "no_detector")
    with pytest.raises(FileNotFoundError, match="--detector.path=.*no_detector: no such detector directory"):
        extend_detector(cfg)


def test_episodes_of_excluded_anomaly_types_are_left_out():
    F, T = False, True
    frames = _labelled([[F, T, F], [F, T, T, F], [F, F]])
    frames.anomaly_type = np.array([0, 1, 0, 0, 2, 2, 0, 0, 0])
    frames.type_names = ["bowl_covered", "bowl_moved"]
    kept = without_episodes_of_types(frames, ["bowl_moved"])
    assert kept.episodes.tolist() == [0, 2]
    assert without_episodes_of_types(frames, []) is frames
    with pytest.raises(ValueError, match="not among the dataset's types"):
        without_episodes_of_types(frames, ["bowl_mvoed"])
