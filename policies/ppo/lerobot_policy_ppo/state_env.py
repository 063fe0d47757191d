"""A LeRobot env as the flat-vector gymnasium env SB3 trains on, through the same observation path as eval.

The wrapper turns each raw observation into the LeRobot batch with LeRobot's own
``preprocess_observation`` (what lerobot-eval and safety-eval feed a policy) and concatenates the policy's
``observation_keys``, so training sees exactly the vector ``PPOPolicy.observation_vector`` builds at run
time, before normalisation; the network's actions reach the env through the same mapping as at run time
(docs/decisions/0023-ppo-policy.md).
"""

import importlib

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import env_to_policy_features, preprocess_observation
from stable_baselines3.common.monitor import Monitor

from .configuration_ppo import PPOConfig
from .modeling_ppo import env_action, network_action_space


def observation_dim(env_cfg: EnvConfig, observation_keys: list[str]) -> int:
    """Length of the concatenated state vector, from the env config's declared features."""
    features = env_to_policy_features(env_cfg)
    missing = [key for key in observation_keys if key not in features]
    if missing:
        raise ValueError(f"--policy.observation_keys names {missing}, which --env.type={env_cfg.type} does not "
                         f"provide; its features are {sorted(features)}.")
    return sum(features[key].shape[0] for key in observation_keys)


def lerobot_state_vector(observation: dict, observation_keys: list[str]) -> torch.Tensor:
    """(B, D) float32: the raw env observation in LeRobot format, the observation keys concatenated."""
    batch = preprocess_observation(observation)
    return torch.cat([batch[key].reshape(batch[key].shape[0], -1).float() for key in observation_keys], dim=-1)


class StateVectorObservation(gym.ObservationWrapper):
    """Raw dict observation -> the policy's (D,) float32 state vector."""

    def __init__(self, env: gym.Env, observation_keys: list[str], dim: int):
        super().__init__(env)
        self.observation_keys = list(observation_keys)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)

    def observation(self, observation: dict) -> np.ndarray:
        return lerobot_state_vector(observation, self.observation_keys)[0].numpy()


def make_raw_env(env_cfg: EnvConfig) -> gym.Env:
    """One env as LeRobot's ``EnvConfig.create_envs`` builds each of its vector env's members."""
    if env_cfg.gym_id not in gym.registry:
        importlib.import_module(env_cfg.package_name)
    return gym.make(env_cfg.gym_id, disable_env_checker=env_cfg.disable_env_checker, **env_cfg.gym_kwargs)


class NetworkAction(gym.ActionWrapper):
    """The network's action in [-1, 1]^k -> the env's action, by the mapping ``PPOPolicy`` executes."""

    def __init__(self, env: gym.Env, policy_cfg: PPOConfig):
        super().__init__(env)
        self.policy_cfg = policy_cfg
        self.action_space = network_action_space(policy_cfg)

    def action(self, action: np.ndarray) -> np.ndarray:
        return env_action(torch.as_tensor(action, dtype=torch.float32)[None], self.policy_cfg)[0].numpy()


def make_training_env(env_cfg: EnvConfig, policy_cfg: PPOConfig) -> gym.Env:
    """The env one SB3 worker steps; Monitor records episode returns and the final ``is_success``."""
    keys = list(policy_cfg.observation_keys)
    env = StateVectorObservation(make_raw_env(env_cfg), keys, observation_dim(env_cfg, keys))
    return Monitor(NetworkAction(env, policy_cfg), info_keywords=("is_success",))
