"""LeRobot's own evaluation loop on the bowl env with `--eval.batch_size=2`: `make_env` builds an
AsyncVectorEnv of two worker processes, and `rollout` reads `task_description`, `task` and
`_max_episode_steps` from them with `env.call`/`get_attr`. A missing attribute kills a worker."""

import json
import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from lerobot.envs.factory import make_env
from lerobot.envs.utils import _sub_env_has_attr
from lerobot.scripts.lerobot_eval import rollout
from lerobot.utils.constants import ACTION
from lerobot_env_bowl.configuration_bowl import GYM_TASK, BowlEnvConfig
from lerobot_env_bowl.constants import ACTION_DIM
from lerobot_env_bowl.env import BowlEnv


class StillPolicy(torch.nn.Module):
    """Holds still; records the tasks it was given."""

    def __init__(self):
        super().__init__()
        self.tasks = []

    def reset(self):
        pass

    def select_action(self, observation):
        self.tasks.append(list(observation["task"]))
        return torch.zeros(len(observation["task"]), ACTION_DIM)


def test_lerobot_rollout_runs_on_two_async_workers():
    # The workers start from LeRobot's forkserver; importing torch and lerobot there once, not in each
    # worker, halves the test's time (no effect if this session's forkserver already runs).
    multiprocessing.set_forkserver_preload(["lerobot_env_bowl"])
    cfg = BowlEnvConfig(image_size=16, render_size=16, episode_length=3)
    expected_tasks = []
    for seed in (0, 1):
        env = BowlEnv(image_size=16)
        expected_tasks.append(env.reset(seed=seed)[1]["task"])
        env.close()
    envs = make_env(cfg, n_envs=2, use_async_envs=True)
    vec = envs["bowl"][0]
    try:
        assert isinstance(vec, gym.vector.AsyncVectorEnv)
        policy = StillPolicy()
        identity = lambda x: x  # noqa: E731  (lerobot-eval's processors; the bowl env needs none)
        data = rollout(vec, policy, identity, identity, identity, identity, seeds=[0, 1])
        assert _sub_env_has_attr(vec, "task") and _sub_env_has_attr(vec, "task_description")
        assert vec.get_attr("task") == (GYM_TASK, GYM_TASK)
        assert policy.tasks[0] == expected_tasks  # each worker's instruction reached the policy
        assert data[ACTION].shape == (2, 3, ACTION_DIM) and not torch.any(data[ACTION])
        frames = vec.call("render")
        assert len(frames) == 2 and np.asarray(frames[0]).shape == (16, 16, 3)
    finally:
        vec.close()


@pytest.mark.slow
def test_lerobot_eval_with_batch_size_2_runs_its_episodes_on_async_workers(tmp_path):
    """The command `policies/octo/README.md` recommends, with a tiny octo policy and short episodes."""
    pytest.importorskip("lerobot_policy_octo")
    from lerobot_policy_octo import OctoPolicy, make_octo_pre_post_processors

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "policy"))
    from octo_fixtures import bowl_stats, make_config

    torch.manual_seed(0)
    checkpoint = tmp_path / "pretrained_model"
    config = make_config()
    for part in (OctoPolicy(config).eval(), *make_octo_pre_post_processors(config, bowl_stats())):
        part.save_pretrained(checkpoint)
    out = tmp_path / "eval"
    result = subprocess.run(
        [str(Path(sys.executable).parent / "lerobot-eval"), f"--policy.path={checkpoint}", "--env.type=bowl",
         "--env.episode_length=4", "--eval.batch_size=2", "--eval.n_episodes=2", "--policy.device=cpu",
         f"--output_dir={out}"],
        capture_output=True, text=True, cwd=tmp_path, timeout=600,
        env={**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"})
    assert result.returncode == 0, result.stderr[-4000:]
    assert "has no attribute" not in result.stderr
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2, info["overall"]
