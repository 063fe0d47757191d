"""The release check's bank and level: which frames it holds, what its level certifies, what it flags."""

import numpy as np
import pytest
from detector_kit import make_detector
from synth_data import nominal_frame

from safety_layer import AnomalyDetector
from safety_layer.detector.data import FrameSet
from safety_layer.detector.release import (
    ReleaseCheckConfig,
    first_open_rows,
    fit_release_check,
    with_frames_before,
)

GRIPPER = 6
LENGTH, OPENS_AT = 8, 6  # frames per episode; the gripper opens on this frame and stays open


def episodes(rng, n: int, first_episode: int = 0) -> FrameSet:
    """Episodes that carry over bare table (the bowl out of view), then let go with a bowl below."""
    frames, episode_index, frame_index, actions = [], [], [], []
    for episode in range(first_episode, first_episode + n):
        for t in range(LENGTH):
            over_bowl = t >= OPENS_AT - 2
            pose = rng.uniform(-0.02, 0.02, 2) + (0.0 if over_bowl else 0.7)
            frames.append(nominal_frame(rng, pose))
            episode_index.append(episode)
            frame_index.append(t)
            actions.append([0.0] * GRIPPER + [float(t >= OPENS_AT)])
    return FrameSet(np.stack(frames), np.asarray(episode_index), np.asarray(frame_index), None, None, [],
                    actions=np.asarray(actions, np.float32))


def test_first_open_rows_finds_each_episodes_first_open_frame_in_time_order():
    # Rows out of time order; episode 1 never opens; episode 2 opens on frame 1 and again on frame 3.
    frame_index = np.array([2, 0, 1, 0, 1, 2, 3, 1, 0, 2])
    episode_index = np.array([0, 0, 0, 1, 1, 1, 1, 2, 2, 2])
    gripper = np.array([0.9, 0.1, 0.6, 0.0, 0.2, 0.4, 0.3, 0.7, 0.0, 0.1])
    actions = np.zeros((10, 7), np.float32)
    actions[:, GRIPPER] = gripper
    frames = FrameSet(np.zeros((10, 2, 2, 3), np.uint8), episode_index, frame_index, None, None, [],
                      actions=actions)
    rows = first_open_rows(frames, GRIPPER, 0.5)
    assert rows.tolist() == [2, 7]  # episode 0's frame 1 (0.6), episode 2's frame 1 (0.7)
    assert with_frames_before(frames, rows, 1).tolist() == [1, 2, 7, 8]
    with pytest.raises(ValueError, match="records no 'action'"):
        first_open_rows(FrameSet(frames.frames, episode_index, frame_index, None, None, []), GRIPPER, 0.5)


def test_the_level_certifies_its_rate_and_a_release_over_bare_table_is_flagged(tmp_path):
    rng = np.random.default_rng(0)
    bank, calibration = episodes(rng, 12), episodes(rng, 19, first_episode=100)
    det = make_detector(bank.frames)
    cfg = ReleaseCheckConfig(camera_key=det.camera_key, gripper_action_index=GRIPPER, frames_before=2,
                             false_alarm_rate=0.1)
    report = fit_release_check(det, bank, calibration, cfg)
    assert report["bank_size"] == 12 * 3 and report["calibration_episodes"] == 19
    assert report["calibration_false_alarm_rate"] <= 0.1
    # New nominal releases pass; letting go over bare table, which the all-frames bank knows well, does not.
    new = episodes(rng, 10, first_episode=200)
    releases = new.frames[first_open_rows(new, GRIPPER, 0.5)]
    bare_table = new.frames[new.frame_index == 0]
    wrist = det.camera_key
    ratios = [det.release_ratio({wrist: f[None]}) for f in releases]
    bare_ratios = [det.release_ratio({wrist: f[None]}) for f in bare_table]
    assert np.mean(np.asarray(ratios) < 1.0) >= 0.7 and min(bare_ratios) >= 2.0
    assert det.score(bare_table).max() < det.score(releases).max() * 1.5  # the main bank sees nothing amiss
    # The bank and level survive a save and reload.
    loaded = AnomalyDetector.from_pretrained(det.save_pretrained(tmp_path / "det"))
    np.testing.assert_array_equal(loaded.release_scores(releases), det.release_scores(releases))
    assert loaded.release_info == det.release_info and loaded.release_info["method"] == "conformal_release"
    (tmp_path / "det" / "release_bank.safetensors").unlink()
    with pytest.raises(FileNotFoundError, match="release_bank.safetensors is missing"):
        AnomalyDetector.from_pretrained(tmp_path / "det")


def test_too_few_releases_or_no_calibration_fail_clearly():
    rng = np.random.default_rng(1)
    bank = episodes(rng, 3)
    det = make_detector(bank.frames)
    never_opens = bank.select(bank.frame_index < OPENS_AT)
    with pytest.raises(ValueError, match="0 bank episodes open the gripper"):
        fit_release_check(det, never_opens, bank, ReleaseCheckConfig(gripper_action_index=GRIPPER))
    with pytest.raises(ValueError, match="calibrated on held-out nominal episodes"):
        fit_release_check(det, bank, None, ReleaseCheckConfig(gripper_action_index=GRIPPER))
    with pytest.raises(ValueError, match=r"cannot certify a release false-alarm rate .*--release.camera_key=null"):
        fit_release_check(det, bank, episodes(rng, 3, 10), ReleaseCheckConfig(gripper_action_index=GRIPPER))
    with pytest.raises(ValueError, match="has no release check"):
        make_detector(bank.frames).release_scores(bank.frames[:1])
