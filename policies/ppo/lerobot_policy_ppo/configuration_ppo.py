"""Configuration of the state-based PPO policy, registered with LeRobot as ``ppo``."""

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE
from torch import nn

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}


@PreTrainedConfig.register_subclass("ppo")
@dataclass
class PPOConfig(PreTrainedConfig):
    """The network of a PPO actor-critic (stable-baselines3's ``ActorCriticPolicy``) on state vectors.

    The policy is trained by ``ppo-train`` (``lerobot_policy_ppo.train``), not lerobot-train; this config
    holds what rebuilds the network and its observation normalisation from ``config.json``
    (docs/decisions/0023-ppo-policy.md).

    Args:
        observation_keys: LeRobot state features concatenated, in this order, into the network's input.
        pi_layers / vf_layers: hidden sizes of the actor and the critic MLPs (SB3's ``net_arch``).
        activation: ``tanh`` or ``relu``.
        log_std_init: initial log standard deviation of the Gaussian action distribution.
        ortho_init: SB3's orthogonal initialisation.
        normalize_observations: standardise the input with the running mean and variance that training
            measured (SB3's ``VecNormalize`` statistics, stored as buffers in ``model.safetensors``), then
            clip it to +-``clip_observations``.
        action_low / action_high: the env's action bounds. The network acts in [-1, 1] per component
            (SB3's advice for a Gaussian policy); its clipped action is mapped linearly onto these bounds.
        controlled_action_indices: the action components the network outputs (empty: all of them); the
            others are ``fixed_action_value`` (0: a relative motion component is left alone).
    """

    observation_keys: list[str] = field(default_factory=lambda: [OBS_STATE, OBS_ENV_STATE])
    pi_layers: list[int] = field(default_factory=lambda: [256, 256])
    vf_layers: list[int] = field(default_factory=lambda: [256, 256])
    activation: str = "tanh"
    log_std_init: float = 0.0
    ortho_init: bool = True

    normalize_observations: bool = True
    clip_observations: float = 10.0
    observation_epsilon: float = 1e-8

    action_low: list[float] = field(default_factory=list)
    action_high: list[float] = field(default_factory=list)
    controlled_action_indices: list[int] = field(default_factory=list)
    fixed_action_value: float = 0.0

    # Normalisation lives inside the policy (the VecNormalize statistics), so the processors pass data through.
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "STATE": NormalizationMode.IDENTITY,
            "ENV": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )

    def __post_init__(self):
        super().__post_init__()
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"`activation` must be one of {sorted(ACTIVATIONS)}, got {self.activation!r}.")
        if not self.observation_keys:
            raise ValueError("`observation_keys` must name at least one state feature, e.g. ['observation.state'].")
        if len(self.action_low) != len(self.action_high):
            raise ValueError(
                f"`action_low` ({len(self.action_low)} values) and `action_high` ({len(self.action_high)}) "
                "must have the same length, the action dimension."
            )
        if any(low > high for low, high in zip(self.action_low, self.action_high, strict=True)):
            raise ValueError("`action_low` must not exceed `action_high` in any component.")

    @property
    def observation_dim(self) -> int:
        return sum(self.input_features[key].shape[0] for key in self.observation_keys)

    @property
    def action_dim(self) -> int:
        return self.action_feature.shape[0]

    @property
    def network_action_indices(self) -> list[int]:
        return list(self.controlled_action_indices) or list(range(self.action_dim))

    def validate_features(self) -> None:
        for key in self.observation_keys:
            feature = self.input_features.get(key)
            if feature is None:
                raise ValueError(
                    f"PPO's observation key {key!r} is not among the input features {list(self.input_features)}; "
                    "set `--policy.observation_keys` to the env's state features."
                )
            if feature.type not in (FeatureType.STATE, FeatureType.ENV) or len(feature.shape) != 1:
                raise ValueError(f"PPO's observation key {key!r} must be a 1-D state feature, got {feature}.")
        if self.action_feature is None or len(self.action_feature.shape) != 1:
            raise ValueError("PPO needs a 1-D `action` output feature.")
        if len(self.action_low) != self.action_dim:
            raise ValueError(
                f"`action_low`/`action_high` have {len(self.action_low)} values for an action of dimension "
                f"{self.action_dim}: ppo-train writes the env's action bounds there."
            )
        indices = self.network_action_indices
        if len(set(indices)) != len(indices) or not all(0 <= i < self.action_dim for i in indices):
            raise ValueError(f"`controlled_action_indices` {indices} must be distinct indices into the "
                             f"{self.action_dim}-D action.")

    def get_optimizer_preset(self) -> AdamWConfig:
        # Required by PreTrainedConfig; ppo-train optimises with SB3's own Adam (its `learning_rate`).
        return AdamWConfig(lr=3e-4, weight_decay=0.0)

    def get_scheduler_preset(self) -> None:
        return None

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None
