"""A tiny 2-D reach task as a LeRobot env type (``ppo_toy_reach``), to test the PPO plugin without MuJoCo.

The point starts and the target lies uniformly in [-1, 1]^2; an action moves the point by 0.2 x action;
the reward is minus the distance, plus 1 on reaching within 0.1 of the target, which ends the episode.
"""

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

GYM_ID = "ppo_toy/Reach-v0"
TOLERANCE = 0.1


class ToyReachEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self):
        box = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Dict({"agent_pos": box, "environment_state": box})
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def _observation(self) -> dict:
        return {"agent_pos": self.pos.astype(np.float32), "environment_state": self.target.astype(np.float32)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.target = self.np_random.uniform(-1, 1, size=(2, 2))
        return self._observation(), {"is_success": False}

    def step(self, action):
        self.pos = np.clip(self.pos + 0.2 * np.clip(action, -1, 1), -1, 1)
        distance = float(np.linalg.norm(self.pos - self.target))
        success = distance < TOLERANCE
        return self._observation(), -distance + float(success), success, False, {"is_success": success}


if GYM_ID not in gym.registry:
    gym.register(GYM_ID, entry_point=ToyReachEnv)


@EnvConfig.register_subclass("ppo_toy_reach")
@dataclass
class ToyReachEnvConfig(EnvConfig):
    task: str | None = "Reach-v0"
    fps: int = 10
    episode_length: int = 25
    features: dict[str, PolicyFeature] = field(default_factory=lambda: {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(2,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(2,)),
        "environment_state": PolicyFeature(type=FeatureType.ENV, shape=(2,)),
    })
    features_map: dict[str, str] = field(default_factory=lambda: {
        ACTION: ACTION, "agent_pos": OBS_STATE, "environment_state": OBS_ENV_STATE,
    })

    @property
    def package_name(self) -> str:
        return "ppo_toy_env"

    @property
    def gym_id(self) -> str:
        return GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {"max_episode_steps": self.episode_length}
