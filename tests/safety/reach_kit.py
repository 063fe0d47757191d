"""A small real env and policy for testing the safety layer and `safety-eval` without the bowl scene.

ReachEnv: a point end effector that must reach a goal; agent_pos = [x, y, z, gripper]; two 16x16
cameras, each with a top row that shows the position; an optional "occluder" anomaly blacks out the wrist camera for a while and is reported in
info["anomaly"] / info["anomaly_type"] like the bowl env does. ReachPolicy: a real PreTrainedPolicy
(a linear layer) whose weights encode a proportional controller toward the goal.
"""

from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.configs.policies import PreTrainedConfig
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import preprocess_observation
from lerobot.optim.optimizers import AdamConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.processor import (
    AddBatchDimensionProcessorStep,
    DeviceProcessorStep,
    PolicyProcessorPipeline,
    RenameObservationsProcessorStep,
)
from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import nn

from safety_layer.recovery.ladder import RobotLayoutConfig

GOAL = np.array([0.50, 0.00, 0.30])
ENV_TYPE = "_safety_reach_test"
GYM_ID = f"gym_{ENV_TYPE}/Reach-v0"
IMAGE = 16


class ReachEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, anomalies: str | None = None, occluder_start: int = 2, occluder_steps: int = 8,
                 render_mode: str = "rgb_array"):
        self.anomalies, self.occluder_start, self.occluder_steps = anomalies, occluder_start, occluder_steps
        self.render_mode = render_mode
        self.task_description = "reach the goal"
        self.observation_space = gym.spaces.Dict({
            "agent_pos": gym.spaces.Box(-np.inf, np.inf, (4,), np.float64),
            "pixels": gym.spaces.Dict({cam: gym.spaces.Box(0, 255, (IMAGE, IMAGE, 3), np.uint8)
                                       for cam in ("wrist", "scene")}),
        })
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)

    def _occluded(self) -> bool:
        return self.anomalies == "occluder" and 0 <= self.t - self.occluder_start < self.occluder_steps

    def _obs(self):
        shade = int(40 + 200 * np.clip(self.pos[0], 0, 1))
        wrist = np.full((IMAGE, IMAGE, 3), shade, np.uint8)
        scene = np.full((IMAGE, IMAGE, 3), 128, np.uint8)
        # The top row shows where the arm is, as a real camera's view changes as it moves (so an unchanged
        # frame while the arm moves is a stalled camera, which the layer holds on).
        wrist[0, :] = scene[0, :] = np.clip(128 + 400 * (self.pos - GOAL), 0, 255).astype(np.uint8)
        if self._occluded():
            wrist[:] = 0
        return {"agent_pos": np.concatenate([self.pos, [self.gripper]]), "pixels": {"wrist": wrist, "scene": scene}}

    def _info(self):
        occluded, reached = self._occluded(), bool(np.linalg.norm(self.pos - GOAL) < 0.02)
        return {"is_success": reached, "outcome": "reached" if reached else "", "anomaly": occluded,
                "anomaly_type": "occluder" if occluded else ""}

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.pos = GOAL + self.np_random.uniform(-0.15, 0.15, size=3)
        self.gripper = 0.0
        return self._obs(), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        self.pos = self.pos + np.clip(action[:3], -0.03, 0.03)
        self.gripper = float(action[3])
        self.t += 1
        info = self._info()
        return self._obs(), 0.0, info["is_success"], False, info

    def render(self):
        return np.concatenate([self._obs()["pixels"]["wrist"], self._obs()["pixels"]["scene"]], axis=1)


if GYM_ID not in gym.registry:
    gym.register(GYM_ID, entry_point=ReachEnv, max_episode_steps=40)


@EnvConfig.register_subclass(ENV_TYPE)
@dataclass
class ReachEnvConfig(EnvConfig):
    task: str | None = "Reach-v0"
    fps: int = 10
    anomalies: str | None = None
    features: dict[str, PolicyFeature] = field(default_factory=lambda: {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(4,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(4,)),
        "pixels/wrist": PolicyFeature(type=FeatureType.VISUAL, shape=(IMAGE, IMAGE, 3)),
        "pixels/scene": PolicyFeature(type=FeatureType.VISUAL, shape=(IMAGE, IMAGE, 3)),
    })
    features_map: dict[str, str] = field(default_factory=lambda: {
        ACTION: ACTION, "agent_pos": OBS_STATE,
        "pixels/wrist": "observation.images.wrist", "pixels/scene": "observation.images.scene",
    })

    @property
    def gym_kwargs(self) -> dict:
        return {"anomalies": self.anomalies}


@dataclass
class InferenceOnlyConfig(PreTrainedConfig):
    """Config base for the test policies: one observation, one action, no training schedule."""

    @property
    def observation_delta_indices(self):
        return None

    @property
    def action_delta_indices(self):
        return None

    @property
    def reward_delta_indices(self):
        return None

    def get_optimizer_preset(self):
        return AdamConfig(lr=1e-3)

    def get_scheduler_preset(self):
        return None

    def validate_features(self) -> None:
        pass


@PreTrainedConfig.register_subclass("_safety_reach_policy")
@dataclass
class ReachConfig(InferenceOnlyConfig):
    gain: float = 0.5
    # Gaussian noise on each action from torch's global generator: a stochastic policy, as octo's
    # diffusion head is.
    noise_std: float = 0.0

    def validate_features(self) -> None:
        if OBS_STATE not in self.input_features:
            raise ValueError("ReachPolicy needs observation.state")


class ReachPolicy(PreTrainedPolicy):
    config_class = ReachConfig
    name = "_safety_reach_policy"

    def __init__(self, config: ReachConfig, **kwargs):
        super().__init__(config)
        self.linear = nn.Linear(4, 4)
        with torch.no_grad():  # action = gain * (goal - pos), gripper command 0 (closed)
            self.linear.weight.copy_(torch.diag(torch.tensor([-config.gain] * 3 + [0.0])))
            self.linear.bias.copy_(torch.tensor([*(config.gain * GOAL), 0.0]))

    def get_optim_params(self):
        return self.parameters()

    def reset(self):
        pass

    def forward(self, batch):
        loss = ((self.linear(batch[OBS_STATE]) - batch[ACTION]) ** 2).mean()
        return loss, {"loss": loss.item()}

    def predict_action_chunk(self, batch, **kwargs):
        return self.select_action(batch)[:, None]

    def select_action(self, batch, **kwargs):
        action = self.linear(batch[OBS_STATE].float())
        if self.config.noise_std > 0:
            action = action + self.config.noise_std * torch.randn_like(action)
        return action


def make_processors():
    pre = PolicyProcessorPipeline(
        steps=[RenameObservationsProcessorStep(rename_map={}), AddBatchDimensionProcessorStep(),
               DeviceProcessorStep(device="cpu")],
        name="policy_preprocessor")
    post = PolicyProcessorPipeline(steps=[DeviceProcessorStep(device="cpu")], name="policy_postprocessor",
                                   to_transition=policy_action_to_transition,
                                   to_output=transition_to_policy_action)
    return pre, post


def make_policy(noise_std: float = 0.0) -> ReachPolicy:
    cfg = ReachConfig(device="cpu", push_to_hub=False, noise_std=noise_std,
                      input_features={OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(4,))},
                      output_features={ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(4,))})
    return ReachPolicy(cfg)


def save_checkpoint(directory: Path, noise_std: float = 0.0) -> Path:
    policy = make_policy(noise_std)
    policy.save_pretrained(directory)
    for pipeline in make_processors():
        pipeline.save_pretrained(directory)
    return directory


LAYOUT = RobotLayoutConfig(ee_pos_state_indices=[0, 1, 2], translation_action_indices=[0, 1, 2],
                           gripper_action_index=3, action_dim=4, max_translation_per_step=0.03, fps=10.0,
                           workspace_low=[0.2, -0.3, 0.1], workspace_high=[0.8, 0.3, 0.5])


def lerobot_obs(env_obs):
    """What lerobot-eval's rollout hands the policy: batched, float CHW images, plus the task."""
    batched = {"agent_pos": env_obs["agent_pos"][None],
               "pixels": {k: v[None] for k, v in env_obs["pixels"].items()}}
    obs = preprocess_observation(batched)
    obs["task"] = ["reach the goal"]
    return obs
