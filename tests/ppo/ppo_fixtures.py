"""PPO test helpers: a config on the toy reach env's features and an SB3 PPO on that env."""

import numpy as np
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from lerobot_policy_ppo import PPOConfig
from lerobot_policy_ppo.modeling_ppo import actor_critic_kwargs
from lerobot_policy_ppo.state_env import make_training_env
from ppo_toy_env import ToyReachEnvConfig
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

SMALL = {"pi_layers": [16, 16], "vf_layers": [16], "device": "cpu", "action_low": [-1.0, -1.0],
         "action_high": [1.0, 1.0]}


def toy_features() -> tuple[dict[str, PolicyFeature], dict[str, PolicyFeature]]:
    inputs = {OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(2,)),
              OBS_ENV_STATE: PolicyFeature(type=FeatureType.ENV, shape=(2,))}
    return inputs, {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(2,))}


def make_config(**overrides) -> PPOConfig:
    inputs, outputs = toy_features()
    return PPOConfig(input_features=inputs, output_features=outputs, **{**SMALL, **overrides})


def sb3_model_with_statistics(config: PPOConfig, seed: int = 0) -> tuple[PPO, VecNormalize]:
    """An (untrained) SB3 PPO on the toy env whose VecNormalize has seen 200 random steps."""
    venv = VecNormalize(DummyVecEnv([lambda: make_training_env(ToyReachEnvConfig(), config)] * 2),
                        norm_obs=True, norm_reward=False)
    model = PPO("MlpPolicy", venv, policy_kwargs=actor_critic_kwargs(config), seed=seed, device="cpu")
    venv.reset()
    rng = np.random.default_rng(seed)
    for _ in range(100):
        venv.step(rng.uniform(-1, 1, size=(2, 2)).astype(np.float32))
    return model, venv
