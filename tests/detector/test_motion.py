"""MotionDetector: the change over `lag` frames, scored online exactly as offline, saved and loaded by kind."""

import json

import numpy as np
import pytest
import torch
from detector_kit import make_detector
from synth_data import nominal_frame

from safety_layer import AnomalyDetector, MultiCameraDetector, load_detector
from safety_layer.detector.backbone import build_backbone, feature_dim
from safety_layer.detector.bank import MemoryBank
from safety_layer.detector.data import FrameSet
from safety_layer.detector.motion import MotionDetector, lagged_differences
from safety_layer.detector.multi import score_episodes

WRIST, SCENE = "observation.images.wrist", "observation.images.scene"
LAG = 3


def episode(rng, start, velocity, n=16, shake=0.0):
    """A fixed camera's view of a slowly drifting scene; `shake` jerks it back and forth every frame."""
    return np.stack([nominal_frame(rng, start + velocity * t + shake * (-1) ** t * np.ones(2)) for t in range(n)])


def make_motion_detector(nominal_episodes, **kwargs) -> MotionDetector:
    torch.manual_seed(0)
    det = MotionDetector(
        build_backbone("resnet18", "random", feature_layer="layer2"),
        MemoryBank.from_raw_features(torch.zeros(2, feature_dim("resnet18", "layer2"))), lag=LAG,
        arch="resnet18", camera_key=SCENE, frame_hw=(128, 128), image_size=64, **kwargs)
    frames = np.concatenate(nominal_episodes)
    ep = np.repeat(np.arange(len(nominal_episodes)), [len(e) for e in nominal_episodes])
    frame_index = np.concatenate([np.arange(len(e)) for e in nominal_episodes])
    det.bank = MemoryBank.from_raw_features(det.features(lagged_differences(frames, ep, frame_index, LAG)))
    return det


@pytest.fixture(scope="module")
def scenes():
    rng = np.random.default_rng(3)
    nominal = [episode(rng, rng.uniform(-0.1, 0.1, 2), rng.uniform(-0.004, 0.004, 2)) for _ in range(6)]
    held_out = episode(rng, np.zeros(2), np.full(2, 0.003))
    shaken = episode(rng, np.zeros(2), np.full(2, 0.003), shake=0.04)
    return nominal, held_out, shaken


@pytest.fixture(scope="module")
def motion(scenes):
    return make_motion_detector(scenes[0])


def test_lagged_differences_reach_back_lag_frames_within_an_episode_only():
    frames = np.arange(7, dtype=np.uint8)[:, None, None, None].repeat(3, -1) * 10
    ep, frame_index = np.array([0, 0, 0, 0, 0, 1, 1]), np.array([0, 1, 2, 3, 4, 0, 1])
    diffs = lagged_differences(frames, ep, frame_index, lag=3)[:, 0, 0, 0]
    # Episode 0: 0, then against frame 0 until 3 frames precede, then 3 back; episode 1 starts afresh.
    assert diffs.tolist() == [0, 10, 20, 30, 30, 0, 10]
    with pytest.raises(ValueError, match="consecutive frame indices"):
        lagged_differences(frames, ep, np.array([0, 1, 3, 4, 5, 0, 1]), lag=3)


def test_scoring_frame_by_frame_equals_the_offline_differences(motion, scenes):
    _, held_out, shaken = scenes
    frames = np.concatenate([held_out, shaken])
    ep = np.repeat([0, 1], [len(held_out), len(shaken)])
    offline = motion.bank.score(motion.features(lagged_differences(frames, ep, np.concatenate(
        [np.arange(len(held_out)), np.arange(len(shaken))]), LAG))).numpy()
    online = []
    for sequence in (held_out, shaken):
        motion.reset()
        online += [motion.score(frame[None])[0] for frame in sequence]
    np.testing.assert_allclose(online, offline, rtol=1e-5, atol=0.05)  # ~0 distances carry float noise
    # A frame that is only observed (the layer's detection stride) still enters the history.
    motion.reset()
    for frame in shaken[:5]:
        motion.observe({SCENE: frame[None]})
    motion_scores = motion.score(shaken[5:8])
    np.testing.assert_allclose(motion_scores, offline[len(held_out) + 5 : len(held_out) + 8], rtol=1e-5, atol=0.05)


def test_score_episodes_starts_each_recorded_episode_afresh(motion, scenes):
    """Offline scoring of a recorded set (eval scripts) goes through score_views episode by episode, so a
    temporal member's history never spans two episodes."""
    _, held_out, shaken = scenes
    frames = np.concatenate([held_out, shaken])
    ep = np.repeat([0, 1], [len(held_out), len(shaken)])
    frame_index = np.concatenate([np.arange(len(held_out)), np.arange(len(shaken))])
    recorded = FrameSet(frames, ep, frame_index, anomaly=None, anomaly_type=None, type_names=[])
    offline = motion.bank.score(motion.features(lagged_differences(frames, ep, frame_index, LAG))).numpy()
    scores = score_episodes(motion, {SCENE: recorded})
    assert list(scores) == [SCENE] and scores[SCENE].shape == (len(frames),)
    np.testing.assert_allclose(scores[SCENE], offline, rtol=1e-5, atol=0.05)
    motion.reset()  # the second episode's first frame was scored with no history, as after a reset
    assert scores[SCENE][len(held_out)] == pytest.approx(motion.score(shaken[:1])[0], rel=1e-5, abs=0.05)


def test_a_shaken_scene_scores_above_every_nominal_change(motion, scenes):
    _, held_out, shaken = scenes
    motion.reset()
    nominal_scores = motion.score(held_out)
    motion.reset()
    shaken_scores = motion.score(shaken)
    # From the lag on, every frame is compared with one jerked the other way.
    assert shaken_scores[LAG:].min() > nominal_scores.max()
    # Each frame alone looks nominal: a frame detector with the same backbone barely tells them apart.
    frame_det = make_detector(np.concatenate(scenes[0]), image_size=64, feature_layer="layer2", camera_key=SCENE)
    assert frame_det.score(shaken[LAG:]).min() < frame_det.score(held_out).max()


def test_a_motion_member_saves_loads_and_keeps_its_kind(motion, scenes, tmp_path):
    nominal, held_out, shaken = scenes
    wrist = make_detector(np.concatenate(nominal), image_size=64, camera_key=WRIST)
    multi = MultiCameraDetector({WRIST: wrist, f"{SCENE}_motion": motion}, {WRIST: 2.0, f"{SCENE}_motion": 3.0})
    assert multi.camera_keys == (WRIST, SCENE)
    multi.save_pretrained(tmp_path / "det")
    assert json.loads((tmp_path / "det" / "scene_motion" / "config.json").read_text())["kind"] == "motion"
    loaded = load_detector(tmp_path / "det")
    assert isinstance(loaded.members[f"{SCENE}_motion"], MotionDetector) and loaded.members[f"{SCENE}_motion"].lag == LAG
    for det in (multi, loaded):
        det.reset()
    views = {WRIST: held_out, SCENE: shaken}
    np.testing.assert_array_equal(loaded.score(views), multi.score(views))
    assert isinstance(load_detector(tmp_path / "det" / "scene_motion"), MotionDetector)
    with pytest.raises(ValueError, match="holds a 'motion' detector, not a 'frame' one"):
        AnomalyDetector.from_pretrained(tmp_path / "det" / "scene_motion")
    with pytest.raises(ValueError, match="its name must be 'observation.images.scene_motion'"):
        MultiCameraDetector({WRIST: wrist, SCENE: motion}, {WRIST: 2.0, SCENE: 3.0})
    with pytest.raises(ValueError, match="lag must be >= 1"):
        MotionDetector(motion.backbone, motion.bank, lag=0, arch="resnet18", camera_key=SCENE, frame_hw=(128, 128),
                       image_size=64)
