"""Configuration of the Octo-style policy, registered with LeRobot as ``octo``."""

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig, CosineDecayWithWarmupSchedulerConfig, OptimizerConfig

EXECUTION_MODES = ("receding_horizon", "temporal_ensemble")


@OptimizerConfig.register_subclass("octo_adamw")
@dataclass
class FusedAdamWConfig(AdamWConfig):
    """LeRobot's AdamW with torch's fused kernel: on a CPU the default per-parameter loop took a third
    of the optimizer step's time in Python (docs/decisions/0025-fast-training.md)."""

    fused: bool = True


@PreTrainedConfig.register_subclass("octo")
@dataclass
class OctoConfig(PreTrainedConfig):
    """Sizes and training settings of an Octo-style diffusion transformer policy.

    Defaults are the ``cpu-small`` preset (trainable on a laptop CPU within an hour);
    ``safety_layer/configs/policy/octo-small.yaml`` scales it to Octo-Small (12 layers, width 384, 6 heads).

    Token layout (Octo, block-wise causal): ``[task tokens] + [obs tokens(t), readout(t)]`` for
    each step t of the ``n_obs_steps`` history window.

    Args:
        n_obs_steps: history window (Octo's ``window_size``); the first step of an episode is padded.
        chunk_size: actions predicted per readout (Octo's ``action_horizon``).
        execution: ``receding_horizon`` executes ``n_action_steps`` of each chunk before replanning;
            ``temporal_ensemble`` replans every step and averages all chunk predictions for that step.
        image_size: cameras are resized to this square size inside the policy (data stays 128x128).
        wrist_camera / scene_camera: dataset keys of the two cameras; ``use_scene_camera`` adds the
            second camera's tokens, ``use_proprio`` adds one token from ``observation.state``.
        stem_features: channels of the four stride-2 conv stages of Octo's SmallStem.
        use_film: FiLM-condition every stem stage on the mean instruction embedding (Octo's
            ``use_film``, off by default there as here; the cpu-small preset turns it on).
        language_max_length: instruction tokens (MiniLM word pieces, padded).
        num_threads: torch's intra-op threads, set when the policy is built; None leaves torch's
            default. 1 on the 2-core machine: two OpenMP threads beside the data worker's video
            decoding (and any other job) made each update several times slower
            (docs/decisions/0025-fast-training.md).
        diffusion_steps: DDPM steps for training and sampling (cosine schedule, s=0.008).
        diffusion_noise_samples: training only, the (step, noise) draws per readout in the loss; the
            head is cheap beside the backbone, so several draws give a less noisy gradient per step.
        max_action: sampled (normalised) actions are clipped to +-max_action; with MIN_MAX
            normalisation the data lies in [-1, 1].
        history_dropout: training only, the probability that a sample's earlier history steps are
            masked as padding. Without it a small dataset lets the policy copy the motion visible in
            the history instead of grounding the instruction (0 is Octo's behaviour).
        augment_shift / augment_scale / augment_color: training-only image augmentation: random
            translation (fraction of the image), random zoom-in and brightness/contrast jitter.
        augment_colour_swap: training only, the probability that a sample's RGB channels are permuted
            (one of the 5 non-identity permutations, the same for every camera) and the instruction's
            colour words swapped to match, so that the words, not the scene layout, say which object
            is meant. ``colour_words`` are the words for pure red, green and blue objects.
    """

    n_obs_steps: int = 2
    chunk_size: int = 4
    n_action_steps: int = 4
    execution: str = "temporal_ensemble"

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MIN_MAX,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )

    wrist_camera: str = "observation.images.wrist"
    scene_camera: str = "observation.images.scene"
    use_scene_camera: bool = True
    use_proprio: bool = True
    image_size: int = 64
    stem_features: tuple[int, ...] = (16, 32, 64, 128)
    use_film: bool = False

    language_max_length: int = 16
    num_threads: int | None = 1

    dim_model: int = 128
    n_layers: int = 3
    n_heads: int = 4
    dim_feedforward: int = 512
    dropout: float = 0.0

    diffusion_steps: int = 20
    diffusion_noise_samples: int = 1
    head_time_dim: int = 32
    head_hidden_dim: int = 256
    head_num_blocks: int = 3
    max_action: float = 1.0

    history_dropout: float = 0.0

    augment_shift: float = 0.08
    augment_scale: float = 0.1
    augment_color: float = 0.1
    augment_colour_swap: float = 0.0
    colour_words: tuple[str, ...] = ("red", "green", "blue")

    optimizer_lr: float = 3e-4
    optimizer_weight_decay: float = 0.01
    optimizer_grad_clip_norm: float = 1.0
    scheduler_warmup_steps: int = 500
    scheduler_decay_steps: int = 30_000
    scheduler_decay_lr: float = 3e-5

    def __post_init__(self):
        super().__post_init__()
        if self.execution not in EXECUTION_MODES:
            raise ValueError(f"`execution` must be one of {EXECUTION_MODES}, got {self.execution!r}.")
        if not 1 <= self.n_action_steps <= self.chunk_size:
            raise ValueError(
                f"`n_action_steps` ({self.n_action_steps}) must be in [1, chunk_size={self.chunk_size}]."
            )
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"`num_threads` must be >= 1 or None (torch's default), got {self.num_threads}.")
        if self.diffusion_noise_samples < 1:
            raise ValueError(f"`diffusion_noise_samples` must be >= 1, got {self.diffusion_noise_samples}.")
        if self.n_obs_steps < 1:
            raise ValueError(f"`n_obs_steps` must be >= 1, got {self.n_obs_steps}.")
        if not 0.0 <= self.augment_colour_swap <= 1.0:
            raise ValueError(f"`augment_colour_swap` must be in [0, 1], got {self.augment_colour_swap}.")
        if not 0.0 <= self.history_dropout <= 1.0:
            raise ValueError(f"`history_dropout` must be in [0, 1], got {self.history_dropout}.")
        if self.dim_model % self.n_heads != 0:
            raise ValueError(
                f"`dim_model` ({self.dim_model}) must be divisible by `n_heads` ({self.n_heads})."
            )
        if self.image_size % 2 ** len(self.stem_features) != 0:
            raise ValueError(
                f"`image_size` ({self.image_size}) must be divisible by 2**len(stem_features)="
                f"{2 ** len(self.stem_features)}."
            )

    @property
    def camera_keys(self) -> list[str]:
        """Cameras the policy tokenises, in token order."""
        return [self.wrist_camera, self.scene_camera] if self.use_scene_camera else [self.wrist_camera]

    def validate_features(self) -> None:
        for key in self.camera_keys:
            if key not in self.image_features:
                raise ValueError(
                    f"Octo needs the camera {key!r} among the input features; got {list(self.image_features)}. "
                    "Set `wrist_camera`/`scene_camera` or `use_scene_camera=false`."
                )
        if self.use_proprio and self.robot_state_feature is None:
            raise ValueError("`use_proprio=true` needs `observation.state` among the input features.")
        if self.action_feature is None:
            raise ValueError("Octo needs an `action` output feature.")

    def get_optimizer_preset(self) -> FusedAdamWConfig:
        return FusedAdamWConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=self.scheduler_warmup_steps,
            num_decay_steps=self.scheduler_decay_steps,
            peak_lr=self.optimizer_lr,
            decay_lr=self.scheduler_decay_lr,
        )

    @property
    def observation_delta_indices(self) -> list[int] | None:
        # None (LeRobot's "current frame only") for a window of 1: the dataset then returns unstacked
        # (B, ...) observations, which `windowed` gives their single-step window.
        return list(range(1 - self.n_obs_steps, 1)) if self.n_obs_steps > 1 else None

    @property
    def action_delta_indices(self) -> list[int]:
        """Each history step t gets its own chunk a[t : t + chunk_size], as Octo trains every readout."""
        return list(range(1 - self.n_obs_steps, self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        return None
