"""MotionDetector: the change over `lag` frames (optionally with the robot state at both ends), scored online
exactly as offline, saved and loaded by kind."""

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
from safety_layer.detector.motion import MotionDetector, lagged_differences, lagged_states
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
        arch="resnet18", camera_key=SCENE, frame_hw=(128, 128), image_size=64, threshold=1.0, **kwargs)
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


STATE = "observation.state"
STATE_INDICES = [0, 1]


def test_lagged_states_pair_each_frame_with_the_state_lag_frames_earlier():
    states = np.array([[0, 9], [1, 9], [2, 9], [3, 9], [4, 9], [50, 9], [51, 9]], np.float64)
    ep, frame_index = np.array([0, 0, 0, 0, 0, 1, 1]), np.array([0, 1, 2, 3, 4, 0, 1])
    paired = lagged_states(states, ep, frame_index, lag=3, indices=[0])
    # The same reference frames as lagged_differences: the episode's first until 3 frames precede.
    assert paired.tolist() == [[0, 0], [1, 0], [2, 0], [3, 0], [4, 1], [50, 50], [51, 50]]
    with pytest.raises(ValueError, match="S > 2"):
        lagged_states(states, ep, frame_index, lag=3, indices=[2])
    states[3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN or inf"):
        lagged_states(states, ep, frame_index, lag=3, indices=[0])


def drift_states(episode_frames, velocity):
    """The state of an arm whose motion drifts the view: how far it has moved since the episode began."""
    return np.stack([velocity * t for t in range(len(episode_frames))])


def make_state_conditioned(nominal, motion_states, weight=8.0) -> MotionDetector:
    torch.manual_seed(0)
    n_state = 2 * len(STATE_INDICES)
    det = MotionDetector(
        build_backbone("resnet18", "random", feature_layer="layer2"),
        MemoryBank.from_raw_features(torch.zeros(2, feature_dim("resnet18", "layer2") + n_state)), lag=LAG,
        state_key=STATE, state_indices=STATE_INDICES, arch="resnet18", camera_key=SCENE, frame_hw=(128, 128),
        image_size=64, threshold=1.0)  # a finite one: a member loaded alone is judged by its own threshold
    frames, states = np.concatenate(nominal), np.concatenate(motion_states)
    ep = np.repeat(np.arange(len(nominal)), [len(e) for e in nominal])
    frame_index = np.concatenate([np.arange(len(e)) for e in nominal])
    raw = torch.cat([det.features(lagged_differences(frames, ep, frame_index, LAG)),
                     torch.from_numpy(lagged_states(states, ep, frame_index, LAG, STATE_INDICES))], 1)
    weights = torch.cat([torch.ones(raw.shape[1] - n_state), torch.full((n_state,), weight)])
    det.bank = MemoryBank.from_raw_features(raw, weights)
    return det


def test_a_state_conditioned_member_flags_motion_the_state_does_not_explain(tmp_path):
    rng = np.random.default_rng(5)
    starts = [rng.uniform(-0.1, 0.1, 2) for _ in range(8)]
    velocities = [rng.choice([-1, 1], 2) * rng.uniform(0.002, 0.006, 2) for _ in range(8)]
    nominal = [episode(rng, s, v) for s, v in zip(starts, velocities, strict=True)]
    det = make_state_conditioned(nominal, [drift_states(e, v) for e, v in zip(nominal, velocities, strict=True)])
    # A new scene drifting as one of the nominal episodes' did, with the arm state that drift came with.
    velocity = velocities[0]
    moving = episode(rng, np.zeros(2), velocity)
    explained = {SCENE: moving, STATE: drift_states(moving, velocity)}
    unexplained = {SCENE: moving, STATE: drift_states(moving, np.zeros(2))}  # the state says: nothing moved
    scores = {}
    for name, views in (("explained", explained), ("unexplained", unexplained)):
        det.reset()
        scores[name] = det.score_views(views)[SCENE]
    # The same frames: only the state tells them apart, and where it says nothing moved, motion is anomalous.
    assert (scores["unexplained"][LAG:] > scores["explained"][LAG:]).all()
    # Online, frame by frame with skipped frames observed, as offline; and after a save and load.
    det.reset()
    for t in range(4):
        det.observe({SCENE: moving[t : t + 1], STATE: explained[STATE][t : t + 1]})
    np.testing.assert_allclose(det.score(moving[4:], explained[STATE][4:]), scores["explained"][4:], rtol=1e-5,
                               atol=0.05)
    det.save_pretrained(tmp_path / "motion")
    loaded = load_detector(tmp_path / "motion")
    assert loaded.state_key == STATE and loaded.state_indices == STATE_INDICES and loaded.state_keys == (STATE,)
    loaded.reset()
    np.testing.assert_allclose(loaded.score_views(unexplained)[SCENE], scores["unexplained"], rtol=1e-6)
    with pytest.raises(KeyError, match="observation.state"):
        loaded.score_views({SCENE: moving})
    with pytest.raises(ValueError, match="pass the states"):
        loaded.score(moving)
    with pytest.raises(ValueError, match="needs both state_key and state_indices"):
        MotionDetector(det.backbone, det.bank, state_key=STATE, arch="resnet18", camera_key=SCENE,
                       frame_hw=(128, 128), image_size=64)
    with pytest.raises(ValueError, match=r"\+ 4 state dims"):
        MotionDetector(det.backbone, MemoryBank.from_raw_features(torch.zeros(2, 128)), state_key=STATE,
                       state_indices=STATE_INDICES, arch="resnet18", camera_key=SCENE, frame_hw=(128, 128),
                       image_size=64)
