"""lerobot-train with the cpu-small preset on a tiny synthetic bowl dataset, then load as lerobot-eval does."""

import subprocess
import sys

import pytest
import torch
from lerobot.policies.factory import make_pre_post_processors
from octo_fixtures import ACTION_DIM, make_bowl_dataset, raw_observation

from safety_layer.configs import preset_dir

PRESET = preset_dir("policy") / "octo-cpu-small.yaml"


@pytest.mark.slow
def test_lerobot_train_preset_then_load_checkpoint_like_lerobot_eval(tmp_path):
    make_bowl_dataset(tmp_path / "data", n_episodes=3, frames=8)
    output = tmp_path / "train"
    command = [
        sys.executable,
        "-m",
        "lerobot.scripts.lerobot_train",
        f"--config_path={PRESET}",
        "--dataset.repo_id=local/octo_test",
        f"--dataset.root={tmp_path / 'data'}",
        "--dataset.video_backend=pyav",
        f"--output_dir={output}",
        "--steps=3",
        "--batch_size=4",
        "--num_workers=0",
        "--save_freq=3",
        "--log_freq=1",
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300, env=None)
    assert result.returncode == 0, result.stderr[-3000:]
    checkpoint = output / "checkpoints" / "last" / "pretrained_model"

    from lerobot_policy_octo import OctoPolicy

    policy = OctoPolicy.from_pretrained(checkpoint)
    preprocessor, postprocessor = make_pre_post_processors(
        policy.config,
        pretrained_path=str(checkpoint),
        preprocessor_overrides={
            "device_processor": {"device": "cpu"},
            "rename_observations_processor": {"rename_map": {}},
        },
    )
    policy.reset()
    with torch.no_grad():
        action = postprocessor(policy.select_action(preprocessor(raw_observation(2))))
    assert action.shape == (2, ACTION_DIM) and torch.isfinite(action).all()
