"""The console script as a user runs it, from a directory outside the repo, on the bowl scene (slow:
octo on CPU)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("lerobot_env_bowl")
pytest.importorskip("lerobot_policy_octo")


@pytest.mark.slow
def test_safety_eval_console_script_on_bowl(tmp_path):
    out = tmp_path / "out"
    cmd = [str(Path(sys.executable).parent / "safety-eval"), "--policy.type=octo", "--policy.device=cpu",
           "--env.type=bowl", "--eval.n_episodes=1", "--seed=0", f"--output_dir={out}", "--safety=false",
           "--anomalies=camera_covered"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}
    subprocess.run(cmd, check=True, env=env, cwd=tmp_path, timeout=600)  # presets are package data
    info = json.loads((out / "eval_info.json").read_text())
    assert 0.0 <= info["overall"]["pc_success"] <= 100.0 and info["overall"]["n_episodes"] == 1
    assert info["per_episode"][0]["gt_anomalous"] and info["safety"]["anomalies"] == "camera_covered"
    assert list(out.glob("**/*.rrd")) and (out / "tables.md").is_file()
