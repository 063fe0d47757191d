"""MuJoCo bowl-placing scene as a LeRobot env (`--env.type=bowl`), with injectable anomalies.

Importing this package registers the gymnasium id `lerobot_env_bowl/BowlPlace-v0` and the LeRobot
`EnvConfig` named `bowl`; LeRobot's `register_third_party_plugins()` imports it automatically.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering unless the user chose a GL backend

import gymnasium as gym

from lerobot_env_bowl.configuration_bowl import GYM_NAMESPACE, GYM_TASK, BowlEnvConfig

if f"{GYM_NAMESPACE}/{GYM_TASK}" not in gym.registry:
    gym.register(id=f"{GYM_NAMESPACE}/{GYM_TASK}", entry_point="lerobot_env_bowl.env:BowlEnv",
                 max_episode_steps=200)

__all__ = ["BowlEnvConfig"]
