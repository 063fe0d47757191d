"""from_dataset and the console script on a small LeRobotDataset v3 written with LeRobot's own API."""

import json

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from safety_layer.cli.fit_success_model import FitSuccessModelConfig, LocalDatasetConfig, fit, parse_config
from safety_layer.labels import ANOMALY_KEY
from safety_layer.recovery.success_model import load_start_poses

FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (14,), "names": None},
    "action": {"dtype": "float32", "shape": (7,), "names": None},
    "next.success": {"dtype": "bool", "shape": (1,), "names": None},
    ANOMALY_KEY: {"dtype": "bool", "shape": (1,), "names": None},
}


def _write_dataset(root, starts, outcomes, n_frames=4):
    """`outcomes=None`: no `next.success` column, as lerobot-record writes a teleoperated dataset."""
    features = FEATURES if outcomes is not None else {k: v for k, v in FEATURES.items() if k != "next.success"}
    ds = LeRobotDataset.create(repo_id="local/sm_test", fps=10, features=features, root=root,
                               use_videos=False)
    for i, start in enumerate(starts):
        for t in range(n_frames):
            state = np.zeros(14, np.float32)
            state[:3] = start + 0.01 * t  # moves after frame 0: only frame 0 is the start state
            frame = {"observation.state": state, "action": np.zeros(7, np.float32),
                     ANOMALY_KEY: np.array([False]), "task": "put the apple in the bowl"}
            if outcomes is not None:
                frame["next.success"] = np.array([outcomes[i] and t == n_frames - 1])
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()


def test_start_poses_and_fit_from_dataset(tmp_path):
    rng = np.random.default_rng(0)
    starts = rng.normal([0.45, 0.0, 0.3], 0.01, size=(12, 3)).astype(np.float32)
    outcomes = [i % 3 != 0 for i in range(12)]
    _write_dataset(tmp_path / "ds", starts, outcomes)

    got_starts, got_outcomes = load_start_poses("local/sm_test", tmp_path / "ds", [0, 1, 2])
    np.testing.assert_allclose(got_starts, starts, atol=1e-6)
    assert got_outcomes.tolist() == outcomes

    path = fit(FitSuccessModelConfig(dataset=LocalDatasetConfig("local/sm_test", tmp_path / "ds"),
                                     output_dir=tmp_path / "sm", ee_pos_state_indices=[0, 1, 2]))
    meta = json.loads(path.read_text())["metadata"]
    assert meta["n_successful"] == 8 and meta["n_episodes"] == 12
    assert meta["success_key"] == "next.success" and not meta["all_episodes_successful"]


def test_a_dataset_without_outcomes_needs_the_explicit_option(tmp_path):
    rng = np.random.default_rng(1)
    starts = rng.normal([0.45, 0.0, 0.3], 0.01, size=(10, 3)).astype(np.float32)
    _write_dataset(tmp_path / "ds", starts, None)
    cfg = FitSuccessModelConfig(dataset=LocalDatasetConfig("local/sm_test", tmp_path / "ds"),
                                output_dir=tmp_path / "sm", ee_pos_state_indices=[0, 1, 2])
    with pytest.raises(ValueError, match=r"no column 'next.success'.*--all_episodes_successful=true"):
        fit(cfg)
    assert not (tmp_path / "sm").exists()

    cfg.all_episodes_successful = True
    saved = json.loads(fit(cfg).read_text())
    meta = saved["metadata"]
    assert meta["n_successful"] == meta["n_episodes"] == 10
    assert meta["all_episodes_successful"] and meta["success_key"] is None
    np.testing.assert_allclose(saved["support_low"], starts.min(axis=0), atol=1e-6)  # every start was used
    np.testing.assert_allclose(saved["support_high"], starts.max(axis=0), atol=1e-6)


def test_config_path_takes_a_shipped_preset_name_or_a_path(tmp_path):
    by_name = parse_config(["--config_path=fit_success_model_bowl", f"--dataset.root={tmp_path}"])
    assert by_name.ee_pos_state_indices == [0, 1, 2] and by_name.dataset.root == tmp_path
    assert not by_name.all_episodes_successful
    assert parse_config(["--config_path=fit_success_model_bowl", "--all_episodes_successful=true"]).all_episodes_successful
    recipe = tmp_path / "mine.yaml"
    recipe.write_text("ee_pos_state_indices: [3, 4, 5]\n")
    assert parse_config([f"--config_path={recipe}"]).ee_pos_state_indices == [3, 4, 5]
