"""The PPO actor-critic as a LeRobot ``PreTrainedPolicy``: SB3's ``ActorCriticPolicy`` plus baked normalisation.

The network is stable-baselines3's own module, built from ``PPOConfig`` exactly as ``ppo-train`` builds it
for SB3's PPO, so the trained weights copy over by state dict; ``save_pretrained`` writes them with the
observation statistics as ``model.safetensors`` (docs/decisions/0023-ppo-policy.md).
"""

import numpy as np
import torch
from gymnasium import spaces
from lerobot.policies.pretrained import PreTrainedPolicy
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.running_mean_std import RunningMeanStd
from torch import Tensor

from .configuration_ppo import ACTIVATIONS, PPOConfig


class CheckpointMismatchError(ValueError):
    """A checkpoint's tensors do not match the network its config.json describes."""


def actor_critic_kwargs(config: PPOConfig) -> dict:
    """SB3 ``policy_kwargs`` for this config: ppo-train gives them to SB3's PPO, PPOPolicy to its own net."""
    return {
        "net_arch": {"pi": list(config.pi_layers), "vf": list(config.vf_layers)},
        "activation_fn": ACTIVATIONS[config.activation],
        "log_std_init": config.log_std_init,
        "ortho_init": config.ortho_init,
    }


def _constant_schedule(_progress: float) -> float:
    return 0.0


def env_action(network_action: Tensor, config: PPOConfig) -> Tensor:
    """(B, k) network action in [-1, 1] -> (B, A) env action: clipped, mapped onto the env's bounds, the
    uncontrolled components at ``fixed_action_value``. Training (``state_env``) and ``select_action`` both
    call it, so SB3 learns on exactly the actions the policy later executes."""
    low = torch.as_tensor(config.action_low, dtype=torch.float32, device=network_action.device)
    high = torch.as_tensor(config.action_high, dtype=torch.float32, device=network_action.device)
    indices = config.network_action_indices
    action = torch.full((network_action.shape[0], config.action_dim), config.fixed_action_value,
                        dtype=torch.float32, device=network_action.device)
    unit = (network_action.float().clamp(-1.0, 1.0) + 1.0) / 2.0
    action[:, indices] = low[indices] + unit * (high[indices] - low[indices])
    return action


def network_action_space(config: PPOConfig) -> spaces.Box:
    """The space SB3's PPO acts in: [-1, 1] for each controlled action component."""
    return spaces.Box(-1.0, 1.0, shape=(len(config.network_action_indices),), dtype=np.float32)


class PPOPolicy(PreTrainedPolicy):
    """Deterministic PPO actor on the concatenated state features of a LeRobot observation batch."""

    config_class = PPOConfig
    name = "ppo"

    def __init__(self, config: PPOConfig, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        observation_space = spaces.Box(-np.inf, np.inf, shape=(config.observation_dim,), dtype=np.float32)
        action_space = network_action_space(config)
        # The learning rate is SB3's optimiser's, unused here: ppo-train trains SB3's copy of this net.
        self.actor_critic = ActorCriticPolicy(observation_space, action_space, _constant_schedule,
                                              **actor_critic_kwargs(config))
        self.register_buffer("observation_mean", torch.zeros(config.observation_dim))
        self.register_buffer("observation_var", torch.ones(config.observation_dim))

    def load_from_sb3(self, actor_critic: ActorCriticPolicy, observation_rms: RunningMeanStd | None) -> None:
        """Copy SB3's trained network and VecNormalize's observation statistics into this policy."""
        self.actor_critic.load_state_dict(actor_critic.state_dict())
        if self.config.normalize_observations:
            if observation_rms is None:
                raise ValueError("normalize_observations=true needs VecNormalize's observation statistics.")
            self.observation_mean.copy_(torch.as_tensor(observation_rms.mean, dtype=torch.float32))
            self.observation_var.copy_(torch.as_tensor(observation_rms.var, dtype=torch.float32))

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """Refuse a checkpoint whose tensors do not match this config, naming what differs (LeRobot loads
        with strict=False, which would leave a missing tensor at its random initialisation)."""
        expected = self.state_dict()
        missing = sorted(set(expected) - set(state_dict))
        unexpected = sorted(set(state_dict) - set(expected))
        mismatched = [f"{key}: checkpoint {tuple(state_dict[key].shape)} vs config {tuple(expected[key].shape)}"
                      for key in sorted(set(expected) & set(state_dict))
                      if state_dict[key].shape != expected[key].shape]
        if missing or unexpected or mismatched:
            raise CheckpointMismatchError(
                "The PPO checkpoint does not match its config.json (edited layers or observation_keys?).\n"
                f"  shape mismatches: {mismatched[:5]}\n  missing: {missing[:5]}\n  unexpected: {unexpected[:5]}")
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    def get_optim_params(self) -> dict:
        return self.parameters()

    def reset(self):
        """A feed-forward policy keeps no state between steps."""

    def observation_vector(self, batch: dict[str, Tensor]) -> Tensor:
        """The network's (B, D) input: the observation keys concatenated, standardised and clipped."""
        x = torch.cat([batch[key].reshape(batch[key].shape[0], -1).float() for key in self.config.observation_keys],
                      dim=-1)
        if x.shape[-1] != self.config.observation_dim:
            raise ValueError(f"PPO expects {self.config.observation_dim} state values from "
                             f"{self.config.observation_keys}, got {x.shape[-1]}.")
        if self.config.normalize_observations:
            x = (x - self.observation_mean) / torch.sqrt(self.observation_var + self.config.observation_epsilon)
            x = x.clamp(-self.config.clip_observations, self.config.clip_observations)
        return x

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Refused by design: there is no supervised loss to give lerobot-train (decision 0023)."""
        raise TypeError("The PPO policy is trained by reinforcement learning with `ppo-train` "
                        "(python -m lerobot_policy_ppo.train), not by lerobot-train.")

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The deterministic action as a chunk of one, (B, 1, A)."""
        return self.select_action(batch)[:, None]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The Gaussian's mean (SB3's deterministic ``predict``) as an env action, (B, A)."""
        distribution = self.actor_critic.get_distribution(self.observation_vector(batch))
        return env_action(distribution.get_actions(deterministic=True), self.config)
