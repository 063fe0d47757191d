"""door-record writes a LeRobot v3 dataset with the handle estimate and the safety labels."""

import json

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot_env_door.configuration_door import DoorEnvConfig
from lerobot_env_door.record import EPISODES_FILE, DoorRecordConfig, record

from safety_layer.labels import ANOMALY_KEY, ANOMALY_TYPE_KEY, ANOMALY_TYPES_FILE


def test_recording_writes_frames_labels_and_episode_metadata(tmp_path):
    root = tmp_path / "door"
    cfg = DoorRecordConfig(root=root, n_episodes=2, seed=0, env=DoorEnvConfig(image_size=32),
                           anomalies="camera_covered")
    record(cfg)
    ds = LeRobotDataset("local/door", root=root)
    assert ds.meta.total_episodes == 2
    for key in ("observation.images.wrist", "observation.images.scene", "observation.state",
                "observation.environment_state", "action", "next.success", ANOMALY_KEY, ANOMALY_TYPE_KEY):
        assert key in ds.meta.features
    anomaly = np.array([bool(ds.hf_dataset[i][ANOMALY_KEY]) for i in range(len(ds.hf_dataset))])
    assert anomaly.any()
    assert json.loads((root / ANOMALY_TYPES_FILE).read_text()) == ["camera_covered"]
    episodes = [json.loads(line) for line in (root / EPISODES_FILE).read_text().splitlines()]
    assert [e["seed"] for e in episodes] == [0, 1] and all(e["anomaly"]["type"] == "camera_covered" for e in episodes)
    assert sum(e["length"] for e in episodes) == len(ds.hf_dataset)


def test_a_bad_anomaly_spec_or_a_state_only_env_is_refused_before_recording(tmp_path):
    with pytest.raises(ValueError, match="--anomalies"):
        DoorRecordConfig(root=tmp_path / "a", anomalies="bowl_covered")
    with pytest.raises(ValueError, match="--env.obs_type"):
        DoorRecordConfig(root=tmp_path / "b", env=DoorEnvConfig(obs_type="state"))
    assert not (tmp_path / "a").exists()
