"""MuJoCo door-handle scene as a LeRobot env (`--env.type=door`), with injectable anomalies.

Importing this package registers the gymnasium id `lerobot_env_door/DoorHandle-v0` and the LeRobot
`EnvConfig` named `door`; LeRobot's `register_third_party_plugins()` imports it automatically.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering unless the user chose a GL backend

import gymnasium as gym

from lerobot_env_door.configuration_door import GYM_NAMESPACE, GYM_TASK, DoorEnvConfig

if f"{GYM_NAMESPACE}/{GYM_TASK}" not in gym.registry:
    gym.register(id=f"{GYM_NAMESPACE}/{GYM_TASK}", entry_point="lerobot_env_door.env:DoorEnv",
                 max_episode_steps=150)

__all__ = ["DoorEnvConfig"]
