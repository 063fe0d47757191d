"""Octo-style language-conditioned diffusion transformer policy (octo-models/octo, scaled by config).

Tokens: frozen-MiniLM instruction tokens projected to the width, SmallStem image tokens per camera,
an optional proprioception token and one learned readout per history step. A block-wise causal
transformer mixes them; a diffusion head (epsilon prediction, cosine schedule, MLP-ResNet) turns
each step's readout into a chunk of normalised actions.
"""

from collections import deque

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS, OBS_STATE
from torch import Tensor, nn

from .colour_swap import ColourSwap
from .configuration_octo import OctoConfig
from .diffusion_head import DiffusionActionHead
from .text_encoder import FrozenMiniLMEncoder

TASK, OBS, READOUT = 0, 1, 2


class CheckpointMismatchError(ValueError):
    """A checkpoint's tensors do not fit the architecture its config describes."""


def block_causal_attention_rules(n_task: int, n_obs: int, n_steps: int) -> Tensor:
    """Octo's attention rules for the layout ``[task] + [obs(t), readout(t)] * n_steps``.

    Returns ``allowed`` (S, S), True where query i may attend key j. Task sees task; observations
    see task and observations at the same or earlier steps; a readout sees task, observations up
    to its step and itself; nothing attends to a readout from outside, so the head never feeds
    back into the backbone.
    """
    group = [TASK] * n_task
    step = [-1] * n_task
    for t in range(n_steps):
        group += [OBS] * n_obs + [READOUT]
        step += [t] * (n_obs + 1)
    group_t, step_t = torch.tensor(group), torch.tensor(step)
    q_group, k_group = group_t[:, None], group_t[None, :]
    q_step, k_step = step_t[:, None], step_t[None, :]
    sees_task = k_group == TASK
    sees_past_obs = (q_group != TASK) & (k_group == OBS) & (k_step <= q_step)
    sees_own_readout = (q_group == READOUT) & (k_group == READOUT) & (k_step == q_step)
    return sees_task | sees_past_obs | sees_own_readout


class FilmConditioning(nn.Module):
    """Octo's FilmConditioning: per-channel ``x * (1 + scale) + shift`` from a conditioning vector.

    Zero-initialised, so an untrained layer is the identity and the stem starts out unconditioned.
    """

    def __init__(self, cond_dim: int, channels: int):
        super().__init__()
        self.scale = nn.Linear(cond_dim, channels)
        self.shift = nn.Linear(cond_dim, channels)
        for layer in (self.scale, self.shift):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, features: Tensor, cond: Tensor) -> Tensor:
        """features (N, C, H, W), cond (N, cond_dim)."""
        return features * (1 + self.scale(cond)[:, :, None, None]) + self.shift(cond)[:, :, None, None]


class SmallStem(nn.Module):
    """Octo's SmallStem: stride-2 3x3 conv + GroupNorm + ReLU stages, then a 1x1 conv to the width.

    With ``film_cond_dim`` each stage is FiLM-conditioned on the instruction (Octo's ``use_film``),
    so the convolutions can pick out what the instruction names (here: the bowl's colour).
    """

    def __init__(self, features: tuple[int, ...], out_dim: int, film_cond_dim: int | None = None):
        super().__init__()
        layers, in_channels = [], 3
        for channels in features:
            layers += [
                nn.Conv2d(in_channels, channels, kernel_size=3, stride=2, padding=1),
                nn.GroupNorm(min(32, channels // 4), channels),
                nn.ReLU(),
            ]
            in_channels = channels
        self.stages = nn.Sequential(*layers)
        self.films = (
            nn.ModuleList(FilmConditioning(film_cond_dim, channels) for channels in features)
            if film_cond_dim
            else None
        )
        self.embedding = nn.Conv2d(in_channels, out_dim, kernel_size=1)

    def forward(self, images: Tensor, cond: Tensor | None = None) -> Tensor:
        """(N, 3, H, W) in [-1, 1], FiLM condition (N, cond_dim) -> (N, (H/2**stages)*(W/2**stages), out_dim)."""
        if (self.films is None) != (cond is None):
            raise ValueError("A FiLM stem needs a condition, and only a FiLM stem takes one.")
        if self.films is None:
            return self.embedding(self.stages(images)).flatten(2).transpose(1, 2)
        x = images
        for stage, film in enumerate(self.films):
            x = film(self.stages[3 * stage : 3 * stage + 3](x), cond)
        return self.embedding(x).flatten(2).transpose(1, 2)


class TransformerBlock(nn.Module):
    """Pre-LayerNorm transformer block over two streams: the task tokens of each distinct instruction
    and each sample's observation and readout tokens.

    Task tokens attend only to task tokens (Octo's rules), so a batch's samples that share an
    instruction share its task stream: it is computed once per distinct instruction and its keys and
    values are gathered per sample (docs/decisions/0025-fast-training.md). The result equals one
    masked pass over the concatenated sequence.
    """

    def __init__(self, dim: int, n_heads: int, dim_feedforward: int, dropout: float):
        super().__init__()
        self.n_heads = n_heads
        self.dropout = dropout
        self.norm_attn = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.out = nn.Linear(dim, dim)
        self.norm_mlp = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(
            nn.Linear(dim, dim_feedforward), nn.GELU(), nn.Dropout(dropout), nn.Linear(dim_feedforward, dim)
        )

    def _qkv(self, x: Tensor) -> Tensor:
        """(N, S, D) -> (3, N, heads, S, D/heads)."""
        return self.qkv(self.norm_attn(x)).view(*x.shape[:2], 3, self.n_heads, -1).permute(2, 0, 3, 1, 4)

    def _attend(self, x: Tensor, q: Tensor, k: Tensor, v: Tensor, allowed: Tensor) -> Tensor:
        attended = F.scaled_dot_product_attention(
            q, k, v, attn_mask=allowed[:, None], dropout_p=self.dropout if self.training else 0.0
        )
        x = x + self.out(attended.transpose(1, 2).reshape(x.shape))
        return x + self.mlp(self.norm_mlp(x))

    def forward(
        self, task: Tensor, obs: Tensor, instruction: Tensor, task_allowed: Tensor, obs_allowed: Tensor
    ) -> tuple[Tensor, Tensor]:
        """task (U, L, D) per distinct instruction, obs (B, S, D); instruction (B,) indexes task.

        task_allowed (U, L, L) and obs_allowed (B, S, L + S) are True where a query may attend a key.
        """
        q_task, k_task, v_task = self._qkv(task)
        q_obs, k_obs, v_obs = self._qkv(obs)
        keys = torch.cat([k_task[instruction], k_obs], dim=2)
        values = torch.cat([v_task[instruction], v_obs], dim=2)
        return (
            self._attend(task, q_task, k_task, v_task, task_allowed),
            self._attend(obs, q_obs, keys, values, obs_allowed),
        )


class OctoModel(nn.Module):
    """Tokenizers, block-wise causal transformer and diffusion head; works on normalised tensors."""

    def __init__(self, config: OctoConfig, state_dim: int, action_dim: int):
        super().__init__()
        self.config = config
        self.text_encoder = FrozenMiniLMEncoder()
        width = config.dim_model
        window = config.n_obs_steps
        tokens_per_camera = (config.image_size // 2 ** len(config.stem_features)) ** 2
        self.language_proj = nn.Linear(self.text_encoder.hidden_size, width)
        self.task_pos = nn.Parameter(torch.randn(config.language_max_length, width) * 0.02)
        film_dim = self.text_encoder.hidden_size if config.use_film else None
        self.stems = nn.ModuleList(
            SmallStem(config.stem_features, width, film_dim) for _ in config.camera_keys
        )
        self.camera_pos = nn.Parameter(
            torch.randn(len(config.camera_keys), window, tokens_per_camera, width) * 0.02
        )
        self.proprio_proj = nn.Linear(state_dim, width) if config.use_proprio else None
        self.proprio_pos = nn.Parameter(torch.randn(window, 1, width) * 0.02) if config.use_proprio else None
        self.readout_pos = nn.Parameter(torch.randn(window, 1, width) * 0.02)
        self.blocks = nn.ModuleList(
            TransformerBlock(width, config.n_heads, config.dim_feedforward, config.dropout)
            for _ in range(config.n_layers)
        )
        self.final_norm = nn.LayerNorm(width)
        self.head = DiffusionActionHead(config, action_dim)
        self.colour_swap = (
            ColourSwap(tuple(config.colour_words), config.augment_colour_swap)
            if config.augment_colour_swap > 0
            else None
        )

        self.n_obs_tokens = len(config.camera_keys) * tokens_per_camera + int(config.use_proprio)
        allowed = block_causal_attention_rules(config.language_max_length, self.n_obs_tokens, window)
        self.register_buffer("rules", allowed, persistent=False)

    def resize(self, images: Tensor) -> Tensor:
        """(..., 3, H, W) -> (..., 3, S, S) at the policy's input size (antialiased downscale)."""
        size = self.config.image_size
        if images.shape[-2:] == (size, size):
            return images
        flat = F.interpolate(
            images.flatten(0, -4), size=(size, size), mode="bilinear", antialias=True, align_corners=False
        )
        return flat.view(*images.shape[:-2], size, size)

    def augment(self, images: Tensor) -> Tensor:
        """Random shift, zoom-in and brightness/contrast jitter; one draw per sample across its window.

        images: (B, W, 3, H, W) in [0, 1]. Shift/zoom make the wrist view robust to small pose offsets
        and the mild colour jitter to lighting; both keep the bowl colours recognisable.
        """
        cfg = self.config
        batch, window = images.shape[:2]
        flat = images.flatten(0, 1)
        scale = 1 - cfg.augment_scale * torch.rand(batch, device=images.device)
        shift = (torch.rand(batch, 2, device=images.device) * 2 - 1) * 2 * cfg.augment_shift
        theta = torch.zeros(batch, 2, 3, device=images.device)
        theta[:, 0, 0] = theta[:, 1, 1] = scale
        theta[:, :, 2] = shift
        theta = theta.repeat_interleave(window, dim=0)
        grid = F.affine_grid(theta, list(flat.shape), align_corners=False)
        flat = F.grid_sample(flat, grid, mode="bilinear", padding_mode="border", align_corners=False)
        brightness = 1 + cfg.augment_color * (torch.rand(batch, 1, 1, 1, device=images.device) * 2 - 1)
        contrast = 1 + cfg.augment_color * (torch.rand(batch, 1, 1, 1, device=images.device) * 2 - 1)
        flat = flat.view_as(images)
        mean = flat.mean(dim=(-3, -2, -1), keepdim=True)
        flat = (flat - mean) * contrast[:, None] + mean
        return (flat * brightness[:, None]).clamp(0, 1)

    def encode(self, batch: dict[str, Tensor], step_valid: Tensor) -> dict[str, Tensor]:
        """Run the transformer on a windowed batch (cameras (B, W, 3, H, W), state (B, W, S)).

        step_valid (B, W) is False for padded history steps. Returns the output tokens by group:
        ``task`` (B, L, D), ``obs`` (B, W, N, D) and ``readout`` (B, W, D).
        """
        if OBS_LANGUAGE_TOKENS not in batch:
            raise KeyError(
                f"The batch has no {OBS_LANGUAGE_TOKENS!r}: run it through the Octo preprocessor "
                "(make_pre_post_processors), which tokenises the `task` instruction."
            )
        cfg = self.config
        lang_mask = batch[OBS_LANGUAGE_ATTENTION_MASK].bool()
        tokens = batch[OBS_LANGUAGE_TOKENS]
        camera_images = [self.resize(batch[key]) for key in cfg.camera_keys]
        if self.training and self.colour_swap is not None:
            camera_images, tokens = self.colour_swap(camera_images, tokens)
        # A batch repeats a dozen instructions: the task stream runs once per distinct one (0025).
        distinct, instruction = torch.unique(torch.where(lang_mask, tokens, -1), dim=0, return_inverse=True)
        distinct_mask = distinct >= 0
        distinct_tokens = distinct.clamp(min=0)
        lang = self.text_encoder(distinct_tokens, distinct_mask)
        task = self.language_proj(lang) + self.task_pos
        batch_size, window = step_valid.shape
        film_cond = None
        if cfg.use_film:
            # Octo conditions FiLM on the instruction's mean token embedding, one per image.
            pooled = lang.sum(dim=1) / distinct_mask.sum(dim=1, keepdim=True).clamp(min=1)
            film_cond = pooled[instruction].repeat_interleave(window, dim=0)

        obs_groups = []
        for camera, (images, stem) in enumerate(zip(camera_images, self.stems, strict=True)):
            # Augment after resizing: 4x fewer pixels to warp, same effect on the tokens.
            if self.training and (cfg.augment_shift > 0 or cfg.augment_scale > 0 or cfg.augment_color > 0):
                images = self.augment(images)
            image_tokens = stem(images.flatten(0, 1) * 2 - 1, film_cond)
            obs_groups.append(image_tokens.view(batch_size, window, -1, cfg.dim_model) + self.camera_pos[camera])
        if self.proprio_proj is not None:
            obs_groups.append(self.proprio_proj(batch[OBS_STATE])[:, :, None] + self.proprio_pos)
        obs_tokens = torch.cat(obs_groups, dim=2)
        readouts = self.readout_pos.expand(batch_size, -1, -1, -1)
        obs = torch.cat([obs_tokens, readouts], dim=2).flatten(1, 2)

        n_task = cfg.language_max_length
        task_allowed = self.rules[None, :n_task, :n_task] & distinct_mask[:, None, :]
        key_valid = torch.cat(
            [lang_mask, step_valid.repeat_interleave(self.n_obs_tokens + 1, dim=1)], dim=1
        )
        obs_allowed = self.rules[None, n_task:] & key_valid[:, None, :]
        for block in self.blocks:
            task, obs = block(task, obs, instruction, task_allowed, obs_allowed)

        per_step_out = self.final_norm(obs).view(batch_size, window, self.n_obs_tokens + 1, cfg.dim_model)
        return {
            "task": self.final_norm(task)[instruction],
            "obs": per_step_out[:, :, :-1],
            "readout": per_step_out[:, :, -1],
        }


def windowed(batch: dict[str, Tensor], keys: list[str], window: int) -> tuple[dict[str, Tensor], Tensor]:
    """Give unwindowed observations (B, ...) a history window by padding earlier steps.

    Returns the windowed batch and step_valid (B, W). Already windowed inputs (as from the
    dataset with ``observation_delta_indices``) keep their ``<key>_is_pad`` padding.
    """
    reference = keys[0]
    if batch[reference].dim() == 5:
        pad = batch.get(f"{reference}_is_pad")
        valid = ~pad.bool() if pad is not None else torch.ones(batch[reference].shape[:2], dtype=torch.bool)
        return batch, valid.to(batch[reference].device)
    out = dict(batch)
    for key in keys:
        out[key] = batch[key].unsqueeze(1).expand(-1, window, *batch[key].shape[1:])
    batch_size = batch[reference].shape[0]
    valid = torch.zeros(batch_size, window, dtype=torch.bool, device=batch[reference].device)
    valid[:, -1] = True
    return out, valid


class OctoPolicy(PreTrainedPolicy):
    """LeRobot policy wrapper: history window, chunked execution and the training loss."""

    config_class = OctoConfig
    name = "octo"

    def __init__(self, config: OctoConfig, **kwargs):
        super().__init__(config)
        config.validate_features()
        if config.num_threads is not None:
            torch.set_num_threads(config.num_threads)
        self.config = config
        self.model = OctoModel(
            config,
            state_dim=config.robot_state_feature.shape[0] if config.use_proprio else 0,
            action_dim=config.action_feature.shape[0],
        )
        self.reset()

    @property
    def observation_keys(self) -> list[str]:
        return self.config.camera_keys + ([OBS_STATE] if self.config.use_proprio else [])

    def get_optim_params(self) -> dict:
        return self.parameters()

    def reset(self):
        """Forget the observation history and any queued or ensembled actions (new episode)."""
        self._history: deque[dict[str, Tensor]] = deque(maxlen=self.config.n_obs_steps)
        self._action_queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)
        self._chunk_history: deque[Tensor] = deque(maxlen=self.config.chunk_size)

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """Refuse checkpoints whose tensors do not match this config, naming what differs."""
        expected = self.state_dict()
        missing = sorted(set(expected) - set(state_dict))
        unexpected = sorted(set(state_dict) - set(expected))
        mismatched = [
            f"{key}: checkpoint {tuple(state_dict[key].shape)} vs config {tuple(expected[key].shape)}"
            for key in sorted(set(expected) & set(state_dict))
            if state_dict[key].shape != expected[key].shape
        ]
        if missing or unexpected or mismatched:
            raise CheckpointMismatchError(
                "The Octo checkpoint does not match its config (was config.json edited or overridden, "
                "e.g. dim_model/n_layers/cameras/chunk_size?).\n"
                f"  shape mismatches: {mismatched[:5]}\n  missing: {missing[:5]}\n  unexpected: {unexpected[:5]}"
            )
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    def _chunks_and_masks(self, batch: dict[str, Tensor], step_valid: Tensor) -> tuple[Tensor, Tensor]:
        """Slice the action sequence a[-W+1 : chunk] into one chunk per history step."""
        cfg = self.config
        actions = batch[ACTION]
        pad = batch.get(f"{ACTION}_is_pad")
        valid = (
            ~pad.bool()
            if pad is not None
            else torch.ones(actions.shape[:2], dtype=torch.bool, device=actions.device)
        )
        expected = cfg.n_obs_steps - 1 + cfg.chunk_size
        if actions.shape[1] != expected:
            raise ValueError(
                f"Expected {expected} actions per sample (action_delta_indices), got {actions.shape[1]}."
            )
        chunks = actions.unfold(1, cfg.chunk_size, 1).transpose(-1, -2)
        mask = valid.unfold(1, cfg.chunk_size, 1) & step_valid[:, :, None]
        return chunks, mask

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        """Diffusion loss over every history step's readout (as Octo), masking padded steps and actions.

        ``reduction="none"`` returns per-sample losses (B,) for lerobot-train's sample weighting.
        """
        if reduction not in ("mean", "none"):
            raise ValueError(f"`reduction` must be 'mean' or 'none', got {reduction!r}.")
        batch, step_valid = windowed(batch, self.observation_keys, self.config.n_obs_steps)
        if self.training and self.config.history_dropout > 0:
            keep_history = (
                torch.rand(step_valid.shape[0], 1, device=step_valid.device) >= self.config.history_dropout
            )
            step_valid = torch.cat([step_valid[:, :-1] & keep_history, step_valid[:, -1:]], dim=1)
        readout = self.model.encode(batch, step_valid)["readout"]
        chunks, mask = self._chunks_and_masks(batch, step_valid)
        loss = self.model.head.loss(readout, chunks, mask, reduction)
        return loss, {"loss": loss.mean().item()}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """Normalised action chunk (B, chunk, A) for the last step of a windowed or single observation."""
        batch, step_valid = windowed(batch, self.observation_keys, self.config.n_obs_steps)
        readout = self.model.encode(batch, step_valid)["readout"][:, -1]
        return self.model.head.sample(readout, noise)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """Next normalised action (B, A) by receding horizon or temporal ensembling over chunks."""
        self._history.append({key: batch[key] for key in self.observation_keys})
        window = self.config.n_obs_steps
        history = [self._history[0]] * (window - len(self._history)) + list(self._history)
        stacked = {key: torch.stack([obs[key] for obs in history], dim=1) for key in self.observation_keys}
        reference = self.observation_keys[0]
        pad = torch.zeros(stacked[reference].shape[:2], dtype=torch.bool, device=stacked[reference].device)
        pad[:, : window - len(self._history)] = True
        windowed_batch = {**batch, **stacked, f"{reference}_is_pad": pad}

        if self.config.execution == "temporal_ensemble":
            self._chunk_history.append(self.predict_action_chunk(windowed_batch, noise=noise))
            # The newest chunk predicts the current step at index 0, a chunk from k steps ago at k.
            predictions = [chunk[:, age] for age, chunk in enumerate(reversed(self._chunk_history))]
            return torch.stack(predictions).mean(dim=0)
        if not self._action_queue:
            chunk = self.predict_action_chunk(windowed_batch, noise=noise)
            self._action_queue.extend(chunk[:, : self.config.n_action_steps].transpose(0, 1))
        return self._action_queue.popleft()
