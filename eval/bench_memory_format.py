"""The detector trunk's speed in PyTorch's two memory formats, side by side on this machine: a DINO
training step as `train_dino` runs it, and the bank's pooled-feature pass at batch 1 and 64.

    uv run python eval/bench_memory_format.py [--threads 1] [--repeats 6] [--out FILE.json]

The formats alternate, one repeat of each in turn, so that load from other jobs falls on both alike;
the ratio of medians is what to read (docs/decisions/0033-channels-last.md). The trunks are plain
torchvision ResNets: `ResNetTrunk` itself always runs channels_last.
"""

import argparse
import copy
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch
import torchvision
from lightly.loss import DINOLoss
from lightly.models.modules import DINOProjectionHead
from torch import nn

from safety_layer.detector.backbone import FEATURE_DIMS, FEATURE_LAYERS
from safety_layer.detector.dino import DinoConfig, _BackboneWithHead, _MultiViewFrames, make_transform

FORMATS = {"contiguous": torch.contiguous_format, "channels_last": torch.channels_last}


def dino_views(cfg: DinoConfig, image_size: int, batch_size: int) -> list[torch.Tensor]:
    frames = np.random.default_rng(0).integers(0, 256, (batch_size, image_size, image_size, 3), dtype=np.uint8)
    dataset = _MultiViewFrames(frames, make_transform(cfg, image_size))
    return [torch.stack(views) for views in zip(*(dataset[i] for i in range(batch_size)), strict=True)]


def plain_trunk(arch: str, feature_layer: str = "layer4") -> nn.Sequential:
    """The ResNet as far as `feature_layer`, pooled: conv1, bn1, relu, maxpool, the stages, then the mean."""
    children = list(getattr(torchvision.models, arch)(weights=None).children())
    return nn.Sequential(*children[: 4 + FEATURE_LAYERS.index(feature_layer) + 1], nn.AdaptiveAvgPool2d(1),
                         nn.Flatten())


def dino_step(arch: str, cfg: DinoConfig, views: list[torch.Tensor], memory_format: torch.memory_format):
    """A closure running one DINO update (teacher forward, student forward and backward, AdamW)."""
    torch.manual_seed(0)
    backbone = plain_trunk(arch)
    dim = FEATURE_DIMS[arch]
    student = _BackboneWithHead(backbone, DINOProjectionHead(dim, cfg.head_hidden_dim, cfg.bottleneck_dim,
                                                             cfg.output_dim, freeze_last_layer=1))
    teacher = _BackboneWithHead(copy.deepcopy(backbone), DINOProjectionHead(
        dim, cfg.head_hidden_dim, cfg.bottleneck_dim, cfg.output_dim, freeze_last_layer=-1))
    teacher.load_state_dict(student.state_dict())
    student.to(memory_format=memory_format)
    teacher.to(memory_format=memory_format)
    views = [v.contiguous(memory_format=memory_format) for v in views]
    criterion = DINOLoss(output_dim=cfg.output_dim)
    optimizer = torch.optim.AdamW(student.parameters(), lr=cfg.lr)

    def step() -> None:
        with torch.no_grad():
            teacher_out = teacher(views[:2])
        loss = criterion(teacher_out, student(views), epoch=0)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    return step


def feature_pass(arch: str, feature_layer: str, image_size: int, batch_size: int,
                 memory_format: torch.memory_format):
    backbone = plain_trunk(arch, feature_layer).eval().to(memory_format=memory_format)
    images = torch.rand(batch_size, 3, image_size, image_size).contiguous(memory_format=memory_format)

    def run() -> None:
        with torch.inference_mode():
            backbone(images)

    return run


def alternate(closures: dict[str, callable], repeats: int) -> dict[str, float]:
    """Median seconds per call of each closure, run in turn `repeats` times after one warm-up each."""
    for fn in closures.values():
        fn()
    times = {name: [] for name in closures}
    for _ in range(repeats):
        for name, fn in closures.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: float(np.median(t)) for name, t in times.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=6)
    parser.add_argument("--arch", default="resnet18")
    parser.add_argument("--feature_layer", default="layer2")
    parser.add_argument("--image_size", type=int, default=128)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = DinoConfig()
    views = dino_views(cfg, args.image_size, cfg.batch_size)
    results = {"machine": platform.processor() or platform.machine(), "threads": args.threads,
               "arch": args.arch, "image_size": args.image_size, "repeats": args.repeats}
    sections = {"dino_step_s": {name: dino_step(args.arch, cfg, views, fmt) for name, fmt in FORMATS.items()}}
    for batch in (1, 64):
        sections[f"features_{args.feature_layer}_batch{batch}_s"] = {
            name: feature_pass(args.arch, args.feature_layer, args.image_size, batch, fmt)
            for name, fmt in FORMATS.items()}
    for section, closures in sections.items():
        medians = alternate(closures, args.repeats if section == "dino_step_s" else 10 * args.repeats)
        results[section] = {**medians, "speedup": medians["contiguous"] / medians["channels_last"]}
        print(f"{section}: " + ", ".join(f"{k} {v:.4g}" for k, v in results[section].items()), flush=True)
    if args.out:
        args.out.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
