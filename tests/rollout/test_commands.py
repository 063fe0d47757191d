"""The two commands end to end on the simulated robot with a tiny untrained policy: `lerobot-rollout`
unmodified, and `safety-rollout` (python -m safety_layer.rollout) with a real detector."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from artifacts_kit import build_artifacts
from rollout_kit import IMAGE_SIZE

pytestmark = pytest.mark.slow  # each command starts a Python with LeRobot, torch and MuJoCo

ROBOT = ["--robot.type=bowl_sim", f"--robot.image_size={IMAGE_SIZE}", "--robot.seed=3", "--fps=30",
         "--duration=3", "--strategy.type=base", "--return_to_initial_position=false", "--play_sounds=false"]


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory):
    return build_artifacts(tmp_path_factory.mktemp("artifacts"))


def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-4000:]
    return done


def test_lerobot_rollout_drives_the_simulated_robot_unmodified(artifacts, tmp_path):
    policy, _ = artifacts
    done = run([sys.executable, "-m", "lerobot.scripts.lerobot_rollout", *ROBOT, f"--policy.path={policy}"], tmp_path)
    assert "Rollout finished" in done.stderr


def test_safety_rollout_guards_the_same_rollout(artifacts, tmp_path):
    policy, detector = artifacts
    events = tmp_path / "events.jsonl"
    done = run([sys.executable, "-m", "safety_layer.rollout", *ROBOT, f"--policy.path={policy}",
                f"--safety.detector.path={detector}", "--safety.detector.process=false",
                f"--safety.events_path={events}", "--layer.recovery.max_resets=0",
                f"--layer.frame_shape=[{IMAGE_SIZE},{IMAGE_SIZE},3]"], tmp_path)
    assert "safety layer on" in done.stderr and "Rollout finished" in done.stderr
    for line in events.read_text().splitlines() if events.exists() else []:
        assert json.loads(line)["event"]  # any event it logged is a readable record
