"""from_dataset and the console script on a small LeRobotDataset v3 written with LeRobot's own API."""

import json

import numpy as np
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
    ds = LeRobotDataset.create(repo_id="local/sm_test", fps=10, features=FEATURES, root=root,
                               use_videos=False)
    for start, ok in zip(starts, outcomes, strict=True):
        for t in range(n_frames):
            state = np.zeros(14, np.float32)
            state[:3] = start + 0.01 * t  # moves after frame 0: only frame 0 is the start state
            ds.add_frame({"observation.state": state, "action": np.zeros(7, np.float32),
                          "next.success": np.array([ok and t == n_frames - 1]),
                          ANOMALY_KEY: np.array([False]), "task": "put the apple in the bowl"})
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


def test_config_path_takes_a_shipped_preset_name_or_a_path(tmp_path):
    by_name = parse_config(["--config_path=fit_success_model_bowl", f"--dataset.root={tmp_path}"])
    assert by_name.ee_pos_state_indices == [0, 1, 2] and by_name.dataset.root == tmp_path
    recipe = tmp_path / "mine.yaml"
    recipe.write_text("ee_pos_state_indices: [3, 4, 5]\n")
    assert parse_config([f"--config_path={recipe}"]).ee_pos_state_indices == [3, 4, 5]
