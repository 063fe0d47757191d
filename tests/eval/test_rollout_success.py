"""eval/rollout_success.sh and eval/rollout_success.py: the guarded-rollout success numbers. The script's
dry run chains each step's output into the next and runs the four conditions on the same seeds; the table
pairs them episode by episode and recomputes the kept run's reported numbers."""

import json
import os
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest
from eval_kit import EVAL

SCRIPT = EVAL / "rollout_success.sh"
KEPT = EVAL / "results" / "rollout_success"


def test_rollout_success_sh_is_valid_bash():
    subprocess.run(["bash", "-n", str(SCRIPT)], check=True)


def test_the_dry_run_trains_on_the_joint_demos_and_runs_four_paired_conditions(tmp_path):
    env = {**os.environ, "DRY_RUN": "1", "OUT": str(tmp_path / "out"), "DEMO": str(tmp_path / "demo")}
    text = subprocess.run(["bash", str(SCRIPT)], env=env, capture_output=True, text=True, check=True).stdout
    commands = [shlex.split(line) for line in text.splitlines()]
    joint = next(c for c in commands if "lerobot_robot_bowl_sim.joint_demos" in c)
    assert f"--src={tmp_path / 'demo/datasets/expert'}" in joint and f"--dst={tmp_path / 'out/joint'}" in joint
    train = next(c for c in commands if "lerobot-train" in c)
    assert "--config_path=safety_layer/configs/policy/act-bowl-sim.yaml" in train
    assert f"--dataset.root={tmp_path / 'out/joint'}" in train
    detector = next(c for c in commands if "safety-train-detector" in c)
    assert not any(a.startswith("--motion") for a in detector)  # its temporal member reads the EE state
    runs = [c for c in commands if "safety-rollout-episodes" in c]
    ckpt = f"--policy.path={tmp_path / 'out/train/checkpoints/last/pretrained_model'}"
    assert len(runs) == 4 and all(ckpt in r and "--seed=8500000" in r and "--robot.target_colour=blue" in r
                                  for r in runs)
    assert sorted(next(a for a in r if a.startswith("--safety.enabled=")) for r in runs) == \
        ["--safety.enabled=false"] * 2 + ["--safety.enabled=true"] * 2
    assert sum("--robot.anomalies=paper" in r for r in runs) == 2


def test_the_table_recomputes_the_kept_run(tmp_path, capsys):
    import rollout_success

    rollout_success.main([str(_copy(KEPT, tmp_path / "kept"))])
    table = capsys.readouterr().out
    assert "| `nominal` | 49/50 (98 %, 90-100) | 49/50 (98 %, 90-100) | +0 / -0, p = 1 |" in table
    assert "| `paper` | 18/50 (36 %, 24-50) | 38/50 (76 %, 63-86) | +24 / -4, p = 0.00018 | 22 -> 11 |" in table
    assert "1.00x without it; under `paper` the layer gains +40 points" in table
    assert (tmp_path / "kept" / "table.md").read_text() == table


def test_runs_on_different_seeds_are_refused(tmp_path):
    import rollout_success

    out = _copy(KEPT, tmp_path / "kept")
    path = out / "episodes/paper/with/episodes_info.json"
    info = json.loads(path.read_text())
    info["episodes"][0]["seed"] += 1000
    path.write_text(json.dumps(info))
    with pytest.raises(ValueError, match="different seeds"):
        rollout_success.success_table(out)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("table.md", "RUN.md"))
    return dst
