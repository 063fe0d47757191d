import json

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot_env_bowl import record as rec
from lerobot_env_bowl.configuration_bowl import BowlEnvConfig
from lerobot_env_bowl.constants import STATE_DIM, SUCCESS_KEY

from safety_layer.labels import ANOMALY_KEY, ANOMALY_TYPE_KEY, ANOMALY_TYPES_FILE


def make_cfg(root, **kw):
    cfg = rec.RecordConfig.__new__(rec.RecordConfig)  # skip __post_init__'s CLI parsing
    defaults = dict(root=root, n_episodes=2, seed=0, repo_id="local/test", policy=None, anomalies=None,
                    env=BowlEnvConfig(), resume=False, keep_failures=True, expert_noise=1.0,
                    device="cpu", video=rec.RecordConfig.__dataclass_fields__["video"].default_factory())
    for key, value in {**defaults, **kw}.items():
        setattr(cfg, key, value)
    if cfg.anomalies:
        cfg.env.anomalies = cfg.anomalies
    return cfg


def episode_meta(root):
    return [json.loads(line) for line in (root / rec.EPISODES_FILE).read_text().splitlines()]


def test_round_trip_through_lerobot_dataset(tmp_path):
    root = tmp_path / "ds"
    rec.record(make_cfg(root, n_episodes=3, anomalies="camera_covered"))
    ds = LeRobotDataset("local/test", root=root, video_backend="pyav")
    meta = episode_meta(root)
    assert ds.meta.total_episodes == 3 and len(meta) == 3
    for key in ("observation.images.wrist", "observation.images.scene", "observation.state", "action",
                SUCCESS_KEY, ANOMALY_KEY, ANOMALY_TYPE_KEY):
        assert key in ds.meta.features
    item = ds[0]
    assert item["observation.images.wrist"].shape == (3, 128, 128)
    assert item["observation.state"].shape == (STATE_DIM,)
    assert item["task"] == meta[0]["task"] and meta[0]["target_colour"] in item["task"]
    assert json.loads((root / ANOMALY_TYPES_FILE).read_text()) == ["camera_covered"]

    columns = ds.hf_dataset.with_format("numpy").select_columns(
        ["episode_index", "frame_index", "observation.state", ANOMALY_KEY, ANOMALY_TYPE_KEY, SUCCESS_KEY])[:]
    for ep, m in enumerate(meta):
        rows = columns["episode_index"] == ep
        assert rows.sum() == m["length"]
        t = columns["frame_index"][rows] / 10.0
        onset, duration = m["anomaly"]["onset_s"], m["anomaly"]["duration_s"]
        expected = (t + 1e-9 >= onset) & (t + 1e-9 < onset + duration)
        np.testing.assert_array_equal(columns[ANOMALY_KEY][rows].reshape(-1), expected)
        np.testing.assert_array_equal(columns[ANOMALY_TYPE_KEY][rows].reshape(-1), expected.astype(int))
        first_state = columns["observation.state"][rows][0]
        np.testing.assert_allclose(first_state[:3], m["start_pos"], atol=0.01)
        assert bool(columns[SUCCESS_KEY][rows].reshape(-1)[-1]) == m["success"]


def test_existing_root_needs_resume_and_resume_appends(tmp_path):
    root = tmp_path / "ds"
    rec.record(make_cfg(root, n_episodes=1))
    with pytest.raises(FileExistsError, match="--resume=true"):
        rec.record(make_cfg(root, n_episodes=1))
    rec.record(make_cfg(root, n_episodes=1, resume=True))
    meta = episode_meta(root)
    assert [m["episode_index"] for m in meta] == [0, 1] and [m["seed"] for m in meta] == [0, 1]
    assert LeRobotDataset("local/test", root=root, video_backend="pyav").meta.total_episodes == 2


def test_interrupt_keeps_finished_episodes(tmp_path, monkeypatch):
    root = tmp_path / "ds"
    real_record_episode = rec.record_episode
    calls = {"n": 0}

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real_record_episode(*args, **kwargs)

    monkeypatch.setattr(rec, "record_episode", interrupted)
    with pytest.raises(KeyboardInterrupt):
        rec.record(make_cfg(root, n_episodes=3))
    ds = LeRobotDataset("local/test", root=root, video_backend="pyav")
    assert ds.meta.total_episodes == 1 and len(ds) == episode_meta(root)[0]["length"]
    assert ds[len(ds) - 1]["observation.state"].shape == (STATE_DIM,)


def test_a_given_actor_is_recorded_with_each_episode_seed(tmp_path):
    class StillActor:  # what a guarded policy's actor looks like to the recorder
        def __init__(self):
            self.seeds, self.resets = [], 0

        def seed(self, seed):
            self.seeds.append(seed)

        def reset(self):
            self.resets += 1

        def act(self, observation, task):
            return np.zeros(7, np.float32)

    root, actor = tmp_path / "ds", StillActor()
    rec.record(make_cfg(root, n_episodes=2, seed=5, env=BowlEnvConfig(episode_length=4)), actor=actor, source="still")
    assert actor.seeds == [5, 6] and actor.resets == 2
    assert [m["seed"] for m in episode_meta(root)] == [5, 6]
    actions = LeRobotDataset("local/test", root=root, video_backend="pyav").hf_dataset.with_format("numpy")["action"]
    assert len(actions) == 8 and not np.any(actions)


def test_a_recording_with_anomalies_stores_each_frames_masks_as_ground_truth(tmp_path):
    from safety_layer.detector.localization import load_masks
    from safety_layer.labels import ANOMALY_MASK_KNOWN_KEY, anomaly_mask_key

    root = tmp_path / "ds"
    rec.record(make_cfg(root, n_episodes=2, anomalies="camera_covered", env=BowlEnvConfig(image_size=32)))
    ds = LeRobotDataset("local/test", root=root, video_backend="pyav")
    assert tuple(ds.meta.features[anomaly_mask_key("observation.images.wrist")]["shape"]) == (32, 32)
    labels = ds.hf_dataset.with_format("numpy").select_columns([ANOMALY_KEY])[:][ANOMALY_KEY].reshape(-1)
    wrist = load_masks("local/test", root, "observation.images.wrist")
    scene = load_masks("local/test", root, "observation.images.scene")
    assert wrist.masks.shape == (len(labels), 32, 32) and wrist.known.all()
    np.testing.assert_array_equal(wrist.masks.any(axis=(1, 2)), labels)  # the cloth, on its frames only
    assert wrist.masks[labels].mean() > 0.5 and not scene.masks.any()
    assert ANOMALY_MASK_KNOWN_KEY in ds.meta.features


def test_an_unlocalised_anomaly_is_stored_as_unknown_and_a_nominal_recording_has_no_masks(tmp_path):
    from lerobot_env_bowl.env import BowlEnv

    from safety_layer.labels import ANOMALY_MASK_KNOWN_KEY, anomaly_mask_key

    env = BowlEnv(image_size=32, anomalies=[{"type": "lighting_change", "at_start": 1.0}])
    try:
        env.reset(seed=0)
        masks = rec.frame_masks(env)
    finally:
        env.close()
    assert not masks[ANOMALY_MASK_KNOWN_KEY][0] and not masks[anomaly_mask_key("scene")].any()
    assert not any(k.startswith("safety.anomaly_mask") for k in rec.dataset_features(32))
