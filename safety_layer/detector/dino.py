"""DINO self-distillation fine-tuning of the backbone on nominal frames (lightly's building blocks).

Student and teacher share the backbone architecture; the teacher is an EMA of the student with a
cosine momentum schedule per step, sees only the global views, and its temperature warms up from
`warmup_teacher_temp` to `teacher_temp` (they must differ, or the warm-up is a no-op as in the
paper's code). Only the student backbone is kept afterwards: its pooled output is the feature.
"""

import copy
import math
import random
import time
from dataclasses import dataclass

import numpy as np
import torch
from lightly.loss import DINOLoss
from lightly.models.modules import DINOProjectionHead
from lightly.models.utils import deactivate_requires_grad, update_momentum
from lightly.transforms.dino_transform import DINOTransform
from lightly.utils.scheduler import cosine_schedule
from PIL import Image
from torch import nn
from tqdm import tqdm


@dataclass
class DinoConfig:
    enabled: bool = True
    epochs: int = 10
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.04
    n_local_views: int = 2
    # Local crops as a fraction of the global crop (DINO's 96 / 224).
    local_crop_ratio: float = 96 / 224
    # DINO's photometric augmentations (lightly's DINOTransform defaults). Self-distillation makes the
    # features invariant to whatever the views differ by, so an augmentation that imitates an anomaly
    # (blur for a blurred camera, colour jitter for a lighting change) teaches the detector to ignore it.
    # Probabilities of Gaussian blur on the first global view, the second one and the local views:
    gaussian_blur: tuple[float, float, float] = (1.0, 0.1, 0.5)
    solarization_prob: float = 0.2
    cj_prob: float = 0.8
    random_gray_scale: float = 0.2
    head_hidden_dim: int = 512
    bottleneck_dim: int = 64
    output_dim: int = 2048
    warmup_teacher_temp: float = 0.04
    teacher_temp: float = 0.07
    warmup_teacher_temp_epochs: int = 3
    momentum_start: float = 0.996
    freeze_last_layer_epochs: int = 1
    grad_clip: float = 3.0
    num_workers: int = 0
    # Cap on the nominal frames DINO trains on (a random subset); None uses all of them.
    max_frames: int | None = None
    use_accelerate: bool = False


class _BackboneWithHead(nn.Module):
    """Runs all views of one resolution in one batch, and all views in one call (one DDP forward)."""

    def __init__(self, backbone: nn.Module, head: DINOProjectionHead):
        super().__init__()
        self.backbone, self.head = backbone, head

    def forward(self, views: list[torch.Tensor]) -> list[torch.Tensor]:
        outputs, start = [], 0
        while start < len(views):
            end = start
            while end < len(views) and views[end].shape[-1] == views[start].shape[-1]:
                end += 1
            outputs.extend(self.head(self.backbone(torch.cat(views[start:end]))).chunk(end - start))
            start = end
        return outputs


class _MultiViewFrames(torch.utils.data.Dataset):
    def __init__(self, frames: np.ndarray, transform: DINOTransform):
        self.frames, self.transform = frames, transform

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> list[torch.Tensor]:
        return self.transform(Image.fromarray(self.frames[i]))


def make_transform(cfg: DinoConfig, image_size: int) -> DINOTransform:
    """DINO's augmentations with the crops sized to the camera images instead of ImageNet's 224/96."""
    return DINOTransform(
        global_crop_size=image_size,
        local_crop_size=max(16, round(image_size * cfg.local_crop_ratio)),
        n_local_views=cfg.n_local_views,
        gaussian_blur=tuple(cfg.gaussian_blur),
        solarization_prob=cfg.solarization_prob,
        cj_prob=cfg.cj_prob,
        random_gray_scale=cfg.random_gray_scale,
    )


def train_dino(
    backbone: nn.Module, feature_dim: int, frames: np.ndarray, image_size: int, cfg: DinoConfig,
    device: torch.device, seed: int = 0, progress: bool = True,
) -> dict:
    """Fine-tunes `backbone` in place; returns the per-epoch mean loss and the wall time."""
    if cfg.warmup_teacher_temp == cfg.teacher_temp and cfg.warmup_teacher_temp_epochs > 0:
        raise ValueError("warmup_teacher_temp equals teacher_temp: the teacher-temperature warm-up would do nothing")
    if len(frames) < 2:
        raise ValueError(f"DINO needs at least 2 nominal frames, got {len(frames)}")
    generator = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    # lightly's GaussianBlur and RandomSolarization draw from the global NumPy RNG, torchvision from
    # Python's: without these a rerun with the same seed trains another backbone.
    np.random.seed(seed)
    random.seed(seed)
    if cfg.max_frames is not None and len(frames) > cfg.max_frames:
        frames = frames[np.sort(np.random.default_rng(seed).choice(len(frames), cfg.max_frames, replace=False))]
    batch_size = min(cfg.batch_size, len(frames))
    loader = torch.utils.data.DataLoader(
        _MultiViewFrames(frames, make_transform(cfg, image_size)), batch_size=batch_size, shuffle=True,
        drop_last=True, num_workers=cfg.num_workers, generator=generator,
        collate_fn=lambda batch: [torch.stack(views) for views in zip(*batch, strict=True)],
    )
    def make_head(freeze_last_layer: int) -> DINOProjectionHead:
        return DINOProjectionHead(feature_dim, cfg.head_hidden_dim, cfg.bottleneck_dim, cfg.output_dim,
                                  freeze_last_layer=freeze_last_layer)

    student = _BackboneWithHead(backbone, make_head(cfg.freeze_last_layer_epochs))
    # Built fresh and loaded, because the head's weight-normed layer cannot be deep-copied.
    teacher = _BackboneWithHead(copy.deepcopy(backbone), make_head(-1))
    teacher.load_state_dict(student.state_dict())
    deactivate_requires_grad(teacher)
    criterion = DINOLoss(
        output_dim=cfg.output_dim, warmup_teacher_temp=cfg.warmup_teacher_temp, teacher_temp=cfg.teacher_temp,
        warmup_teacher_temp_epochs=max(1, min(cfg.warmup_teacher_temp_epochs, cfg.epochs)),
    )
    optimizer = torch.optim.AdamW(student.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    total_steps = cfg.epochs * len(loader)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=max(1, total_steps))

    accelerator = None
    if cfg.use_accelerate:
        from accelerate import Accelerator

        accelerator = Accelerator()
        student, optimizer, loader, scheduler = accelerator.prepare(student, optimizer, loader, scheduler)
        device = accelerator.device
    else:
        student.to(device)
    teacher.to(device)
    criterion.to(device)
    raw_student = accelerator.unwrap_model(student) if accelerator else student

    epoch_losses, step = [], 0
    start = time.perf_counter()
    bar = tqdm(total=total_steps, desc="DINO", disable=not progress)
    student.train()
    teacher.train()
    for epoch in range(cfg.epochs):
        losses = []
        for views in loader:
            momentum = cosine_schedule(step, total_steps, cfg.momentum_start, 1.0)
            update_momentum(raw_student, teacher, m=momentum)
            views = [v.to(device, non_blocking=True) for v in views]
            with torch.no_grad():
                teacher_out = teacher(views[:2])
            student_out = student(views)
            loss = criterion(teacher_out, student_out, epoch=epoch)
            optimizer.zero_grad(set_to_none=True)
            if accelerator:
                accelerator.backward(loss)
            else:
                loss.backward()
            raw_student.head.cancel_last_layer_gradients(epoch)
            torch.nn.utils.clip_grad_norm_(raw_student.parameters(), cfg.grad_clip)
            optimizer.step()
            scheduler.step()
            losses.append(loss.item())
            step += 1
            bar.update()
            bar.set_postfix(epoch=epoch, loss=f"{losses[-1]:.3f}")
        epoch_losses.append(float(np.mean(losses)) if losses else math.nan)
    bar.close()
    backbone.eval()
    return {"epoch_losses": epoch_losses, "steps": step, "frames": int(len(frames)),
            "seconds": time.perf_counter() - start}
