"""Octo's diffusion action head (``action_heads.py``): epsilon prediction on a flattened action chunk."""

import math

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from .configuration_octo import OctoConfig


class FourierFeatures(nn.Module):
    """Learnable Fourier features of the diffusion step (Octo's ``FourierFeatures(learnable=True)``)."""

    def __init__(self, dim: int):
        super().__init__()
        self.kernel = nn.Parameter(torch.randn(dim // 2, 1) * 0.2)

    def forward(self, t: Tensor) -> Tensor:
        angles = 2 * math.pi * t[..., None] * self.kernel[:, 0]
        return torch.cat([torch.cos(angles), torch.sin(angles)], dim=-1)


class MLPResNet(nn.Module):
    """Octo's MLPResNet: Dense -> residual blocks (LN, Dense x4, swish, Dense) -> swish -> Dense."""

    def __init__(self, in_dim: int, hidden_dim: int, num_blocks: int, out_dim: int, dropout: float):
        super().__init__()
        self.inp = nn.Linear(in_dim, hidden_dim)
        self.blocks = nn.ModuleList(
            nn.Sequential(
                nn.Dropout(dropout),
                nn.LayerNorm(hidden_dim),
                nn.Linear(hidden_dim, 4 * hidden_dim),
                nn.SiLU(),
                nn.Linear(4 * hidden_dim, hidden_dim),
            )
            for _ in range(num_blocks)
        )
        self.outp = nn.Linear(hidden_dim, out_dim)

    def forward(self, x: Tensor) -> Tensor:
        x = self.inp(x)
        for block in self.blocks:
            x = x + block(x)
        return self.outp(F.silu(x))


def cosine_beta_schedule(steps: int, s: float = 0.008) -> Tensor:
    """Nichol & Dhariwal's cosine schedule, as in Octo's ``diffusion.py``."""
    t = torch.linspace(0, steps, steps + 1, dtype=torch.float64) / steps
    alphas_cumprod = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
    alphas_cumprod = alphas_cumprod / alphas_cumprod[0]
    return (1 - alphas_cumprod[1:] / alphas_cumprod[:-1]).clamp(0, 0.999).float()


class DiffusionActionHead(nn.Module):
    """Octo's DiffusionActionHead: predicts the noise on a flattened action chunk from the readout."""

    def __init__(self, config: OctoConfig, action_dim: int):
        super().__init__()
        self.steps = config.diffusion_steps
        self.noise_samples = config.diffusion_noise_samples
        self.max_action = config.max_action
        self.chunk_shape = (config.chunk_size, action_dim)
        flat_dim = config.chunk_size * action_dim
        self.time_features = FourierFeatures(config.head_time_dim)
        self.time_encoder = nn.Sequential(
            nn.Linear(config.head_time_dim, 2 * config.head_time_dim),
            nn.SiLU(),
            nn.Linear(2 * config.head_time_dim, config.head_time_dim),
        )
        self.score_net = MLPResNet(
            config.head_time_dim + config.dim_model + flat_dim,
            config.head_hidden_dim,
            config.head_num_blocks,
            flat_dim,
            config.dropout,
        )
        betas = cosine_beta_schedule(self.steps)
        alphas = 1 - betas
        # Buffers, so the schedule follows the policy's device; not persistent: derived from config.
        self.register_buffer("betas", betas, persistent=False)
        self.register_buffer("alphas", alphas, persistent=False)
        self.register_buffer("alpha_hats", torch.cumprod(alphas, dim=0), persistent=False)

    def predict_noise(self, readout: Tensor, noisy_actions: Tensor, t: Tensor) -> Tensor:
        """readout (..., D), noisy flat actions (..., chunk*A), integer steps t (...) -> noise (..., chunk*A)."""
        time = self.time_encoder(self.time_features(t.float()))
        return self.score_net(torch.cat([time, readout, noisy_actions], dim=-1))

    def loss(self, readout: Tensor, actions: Tensor, mask: Tensor, reduction: str = "mean") -> Tensor:
        """Masked epsilon-MSE; readout (B, W, D), actions (B, W, chunk, A), mask (B, W, chunk).

        ``reduction="none"`` gives one loss per sample (B,), for LeRobot's sample weighting. Each
        readout is trained on ``noise_samples`` independent (step, noise) draws: the head costs little
        beside the backbone pass that made the readout, and more draws lower the loss's variance
        (docs/decisions/0025-fast-training.md).
        """
        if self.noise_samples > 1:
            readout, actions, mask = (x.repeat_interleave(self.noise_samples, dim=1) for x in (readout, actions, mask))
        x0 = actions.clamp(-self.max_action, self.max_action).flatten(-2)
        t = torch.randint(0, self.steps, x0.shape[:-1], device=x0.device)
        noise = torch.randn_like(x0)
        alpha_hat = self.alpha_hats[t][..., None]
        noisy = alpha_hat.sqrt() * x0 + (1 - alpha_hat).sqrt() * noise
        error = (self.predict_noise(readout, noisy, t) - noise) ** 2
        weights = mask[..., None].expand(*mask.shape, self.chunk_shape[1]).flatten(-2).float()
        if reduction == "none":
            return (error * weights).sum(dim=(1, 2)) / weights.sum(dim=(1, 2)).clamp(min=1.0)
        return (error * weights).sum() / weights.sum().clamp(min=1.0)

    def sample(self, readout: Tensor, noise: Tensor | None = None) -> Tensor:
        """DDPM ancestral sampling with clipping; readout (B, D) -> normalised chunk (B, chunk, A)."""
        flat_dim = self.chunk_shape[0] * self.chunk_shape[1]
        x = (
            noise.flatten(1)
            if noise is not None
            else torch.randn(readout.shape[0], flat_dim, device=readout.device)
        )
        for step in reversed(range(self.steps)):
            t = torch.full((readout.shape[0],), step, device=readout.device)
            eps = self.predict_noise(readout, x, t)
            x = (x - (1 - self.alphas[step]) / (1 - self.alpha_hats[step]).sqrt() * eps) / self.alphas[
                step
            ].sqrt()
            if step > 0:
                x = x + self.betas[step].sqrt() * torch.randn_like(x)
            x = x.clamp(-self.max_action, self.max_action)
        return x.view(-1, *self.chunk_shape)
