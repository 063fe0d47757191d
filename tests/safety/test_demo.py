"""safety-demo orchestration: each step reads what the one before wrote, finished steps are cached."""

import json
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from safety_layer.cli import demo
from safety_layer.configs import preset_dir
from safety_layer.detector.splits import split_episodes


def fake_eval_info(condition_pc: float) -> dict:
    return {"overall": {"pc_success": condition_pc, "pc_success_ci95": [0.0, 100.0], "n_episodes": 2},
            "safety": {"enabled": False, "anomalies": None}, "per_episode": []}


def test_steps_chain_outputs_to_inputs(tmp_path):
    steps = demo.build_steps(demo.DemoConfig(output_dir=tmp_path))
    names = [s.name for s in steps]
    assert names[:6] == ["record expert demos", "train the policy", "record nominal policy rollouts",
                         "record anomalous policy rollouts", "train the detector", "fit the success model"]
    assert [n for n in names if n.startswith("evaluate")] == [
        "evaluate: nominal", "evaluate: anomalies_without_layer", "evaluate: anomalies_with_layer"]
    policy = str((tmp_path / "policy/checkpoints/last/pretrained_model").resolve())
    assert f"--policy.path={policy}" in steps[2].command and f"--policy.path={policy}" in steps[-1].command
    assert f"--detector.path={(tmp_path / 'detector').resolve()}" in steps[-1].command
    assert f"--dataset.root={(tmp_path / 'datasets/expert').resolve()}" in steps[1].command
    # Presets by name resolve to the shipped files, so the demo runs from any working directory.
    assert f"--config_path={preset_dir('policy').resolve() / 'octo-cpu-small.yaml'}" in steps[1].command


def test_preset_paths_are_taken_as_given_and_unknown_names_fail_with_the_choices(tmp_path, monkeypatch):
    recipe = tmp_path / "my-policy.yaml"
    recipe.write_text("steps: 10\n")
    monkeypatch.chdir(tmp_path)
    steps = demo.build_steps(demo.DemoConfig(output_dir=tmp_path / "out", policy_config="my-policy.yaml"))
    assert f"--config_path={recipe.resolve()}" in steps[1].command
    with pytest.raises(FileNotFoundError, match="octo-cpu-small"):
        demo.build_steps(demo.DemoConfig(output_dir=tmp_path / "out", policy_config="no-such-recipe"))


def test_finished_steps_are_cached_and_the_rest_run(tmp_path, monkeypatch):
    cfg = demo.DemoConfig(output_dir=tmp_path)
    steps = demo.build_steps(cfg)
    for step in steps[:5]:  # pretend an earlier run got as far as the detector
        step.output.mkdir(parents=True)
        (step.output / ".demo_done").write_text("1 s\n")
    monkeypatch.setattr(demo, "_successful_rollout_lengths", lambda data: np.array([30]))
    ran = []

    def fake_run(command, check):
        ran.append(command)
        out = Path(next(a.split("=", 1)[1] for a in command if a.startswith("--output_dir=")))
        out.mkdir(parents=True, exist_ok=True)
        if "safety-eval" in command[0]:
            (out / "eval_info.json").write_text(json.dumps(fake_eval_info(50.0)))

    monkeypatch.setattr(demo.subprocess, "run", fake_run)
    tables = demo.run_demo(cfg)
    assert len(ran) == 4  # success model + three evaluations; nothing before them re-ran
    # One policy success (< min_policy_successes): the success model falls back to the expert demos.
    assert any(a.startswith("--dataset.repo_id=local/demo_expert") for a in ran[0])
    assert tables.count("50.0%") == 3 and (tmp_path / "tables.md").read_text() == tables


def test_detector_bank_takes_the_policy_rollouts_only_when_enough_succeeded(tmp_path, monkeypatch):
    detector_step = next(s for s in demo.build_steps(demo.DemoConfig(output_dir=tmp_path))
                         if s.name == "train the detector")
    rollouts = f"--rollouts.root={(tmp_path / 'datasets/nominal').resolve()}"
    # The demo's 2 % rate needs 49 calibration frames, and half of 3 successful rollouts is 2 of them:
    # 2 x 30 frames can certify it; 20 + 21 cannot (a fresh-clone demo once failed on 41); 1 cannot split.
    for lengths, uses_rollouts in (([30, 30, 30], True), ([20, 21, 30], False), ([100], False)):
        monkeypatch.setattr(demo, "_successful_rollout_lengths", lambda data, n=lengths: np.array(n))
        command = detector_step.command()
        assert f"--dataset.root={(tmp_path / 'datasets/expert').resolve()}" in command
        assert (rollouts in command) == uses_rollouts
        assert "--camera_keys=[observation.images.wrist,observation.images.scene]" in command
        assert "--motion.camera_key=observation.images.scene" in command
        assert not any(a.startswith("--release") for a in command)  # the release bank is gone
    wrist_only = next(s for s in demo.build_steps(demo.DemoConfig(
        output_dir=tmp_path, detector_camera_keys=["observation.images.wrist"])) if s.name == "train the detector")
    command = wrist_only.command()
    assert "--camera_key=observation.images.wrist" in command
    assert not any(a.startswith(("--camera_keys", "--motion")) for a in command)


def test_fewest_calibration_frames_bounds_every_split_the_detector_can_make():
    lengths = np.array([12, 40, 25, 31, 18, 60, 22])
    fewest = demo.fewest_calibration_frames(lengths, 0.5)
    rng = np.random.default_rng(0)
    held_frames = [lengths[split_episodes(np.arange(len(lengths)), 0.5, rng)[1]].sum() for _ in range(200)]
    assert fewest == 12 + 18 + 22 + 25 == min(held_frames)  # 4 of 7 held out; some split holds the shortest
    assert demo.fewest_calibration_frames(np.array([50]), 0.5) == 0


def test_successful_rollout_lengths_are_read_from_the_recorded_dataset(tmp_path):
    features = {"observation.state": {"dtype": "float32", "shape": (3,), "names": None},
                "next.success": {"dtype": "bool", "shape": (1,), "names": None}}
    ds = LeRobotDataset.create(repo_id="local/demo_nominal", fps=10, features=features,
                               root=tmp_path / "nominal", use_videos=False)
    for length, succeeds in ((5, True), (7, False), (3, True)):
        for t in range(length):
            ds.add_frame({"observation.state": np.zeros(3, np.float32),
                          "next.success": np.array([succeeds and t == length - 1]), "task": "t"})
        ds.save_episode()
    ds.finalize()
    assert demo._successful_rollout_lengths(tmp_path).tolist() == [5, 3]
