"""safety-demo orchestration: each step reads what the one before wrote, finished steps are cached."""

import json
from pathlib import Path

import numpy as np

from safety_layer.cli import demo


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


def test_finished_steps_are_cached_and_the_rest_run(tmp_path, monkeypatch):
    cfg = demo.DemoConfig(output_dir=tmp_path)
    steps = demo.build_steps(cfg)
    for step in steps[:5]:  # pretend an earlier run got as far as the detector
        step.output.mkdir(parents=True)
        (step.output / ".demo_done").write_text("1 s\n")
    monkeypatch.setattr(demo, "load_start_poses",
                        lambda repo_id, root, idx: (np.zeros((3, 3)), np.array([True, False, False])))
    ran = []

    def fake_run(command, check, cwd):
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
    for outcomes, uses_rollouts in (([True, True, False], True), ([True, False, False], False)):
        monkeypatch.setattr(demo, "load_start_poses",
                            lambda repo_id, root, idx, o=outcomes: (np.zeros((3, 3)), np.array(o)))
        command = detector_step.command()
        assert f"--dataset.root={(tmp_path / 'datasets/expert').resolve()}" in command
        assert (rollouts in command) == uses_rollouts
        assert "--camera_keys=[observation.images.wrist,observation.images.scene]" in command
        assert "--motion.camera_key=observation.images.scene" in command
    wrist_only = next(s for s in demo.build_steps(demo.DemoConfig(
        output_dir=tmp_path, detector_camera_keys=["observation.images.wrist"])) if s.name == "train the detector")
    command = wrist_only.command()
    assert "--camera_key=observation.images.wrist" in command
    assert not any(a.startswith(("--camera_keys", "--motion")) for a in command)
