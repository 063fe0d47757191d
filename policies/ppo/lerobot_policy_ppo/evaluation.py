"""Seeded episodes of the exported ``PPOPolicy`` on a raw env, as ppo-train's periodic evaluation.

It runs the LeRobot policy (not SB3's copy) on LeRobot-format observations, so a checkpoint is judged on
the path safety-eval runs it on.
"""

from dataclasses import asdict, dataclass

import numpy as np
import torch
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import preprocess_observation

from .modeling_ppo import PPOPolicy
from .state_env import make_raw_env


@dataclass
class EvalResult:
    n_episodes: int
    successes: int
    mean_return: float
    mean_length: float

    @property
    def success_rate(self) -> float:
        return self.successes / self.n_episodes

    def to_dict(self) -> dict:
        return {**asdict(self), "success_rate": self.success_rate}


@torch.no_grad()
def evaluate(policy: PPOPolicy, env_cfg: EnvConfig, n_episodes: int, seed: int) -> EvalResult:
    """Episodes seeded ``seed`` .. ``seed + n_episodes - 1``; one succeeds if any step's ``is_success`` is true."""
    env = make_raw_env(env_cfg)
    successes, returns, lengths = 0, [], []
    try:
        for episode in range(n_episodes):
            observation, info = env.reset(seed=seed + episode)
            policy.reset()
            total, steps, success, done = 0.0, 0, bool(info.get("is_success", False)), False
            while not done:
                action = policy.select_action(preprocess_observation(observation))[0].cpu().numpy()
                observation, reward, terminated, truncated, info = env.step(action)
                total, steps = total + float(reward), steps + 1
                success = success or bool(info["is_success"])
                done = terminated or truncated
            successes += success
            returns.append(total)
            lengths.append(steps)
    finally:
        env.close()
    return EvalResult(n_episodes, successes, float(np.mean(returns)), float(np.mean(lengths)))
