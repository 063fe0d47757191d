"""torchvision ResNet trunks (pooled, fc removed) used as the detector's feature extractor."""

from pathlib import Path

import torch
import torchvision
from safetensors.torch import load_file
from torch import nn

FEATURE_DIMS = {"resnet18": 512, "resnet34": 512, "resnet50": 2048}
INITS = ("random", "imagenet", "file")


class ResNetTrunk(nn.Module):
    """ResNet up to global average pooling: (B, 3, S, S) -> (B, feature_dim)."""

    def __init__(self, resnet: torchvision.models.ResNet):
        super().__init__()
        self.body = nn.Sequential(*list(resnet.children())[:-1])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x).flatten(1)


def build_backbone(arch: str = "resnet18", init: str = "random", weights_path: str | None = None) -> ResNetTrunk:
    """Builds the trunk; `imagenet` fails loudly offline rather than silently using random weights."""
    if arch not in FEATURE_DIMS:
        raise ValueError(f"unknown backbone arch {arch!r}; choose one of {sorted(FEATURE_DIMS)}")
    if init not in INITS:
        raise ValueError(f"unknown backbone init {init!r}; choose one of {INITS}")
    constructor = getattr(torchvision.models, arch)
    if init == "imagenet":
        weights = torchvision.models.get_model_weights(arch).DEFAULT
        try:
            resnet = constructor(weights=weights)
        except Exception as err:  # any download / cache failure: surface it, never fall back
            raise RuntimeError(
                f"could not load ImageNet weights {weights} for {arch} (no network and not in the torch hub "
                f"cache at {torch.hub.get_dir()}): {err}. Use --backbone.init=random, or "
                f"--backbone.init=file --backbone.weights_path=WEIGHTS.safetensors"
            ) from err
        return ResNetTrunk(resnet)
    resnet = constructor(weights=None)
    if init == "file":
        if not weights_path:
            raise ValueError("backbone.init=file needs backbone.weights_path (a .safetensors state dict)")
        load_weights_file(resnet, Path(weights_path))
    return ResNetTrunk(resnet)


def load_weights_file(resnet: torchvision.models.ResNet, path: Path) -> None:
    """Loads a ResNet or trunk state dict from safetensors (or a weights-only torch file)."""
    if not path.is_file():
        raise FileNotFoundError(f"backbone weights file {path} does not exist")
    if path.suffix == ".safetensors":
        state = load_file(str(path))
    else:
        state = torch.load(path, map_location="cpu", weights_only=True)
    trunk_prefix = "body."
    if any(k.startswith(trunk_prefix) for k in state):
        names = [n for n, _ in resnet.named_children()][:-1]
        state = {_trunk_key_to_resnet(k[len(trunk_prefix):], names): v for k, v in state.items()}
    try:
        missing, unexpected = resnet.load_state_dict(state, strict=False)
    except RuntimeError as err:  # shape mismatches
        raise ValueError(f"weights file {path} does not fit this ResNet: {err}") from err
    missing = [k for k in missing if not k.startswith("fc.")]
    if missing or unexpected:
        raise ValueError(
            f"weights file {path} does not fit this ResNet: missing {missing[:5]}, unexpected {unexpected[:5]}"
        )


def _trunk_key_to_resnet(key: str, child_names: list[str]) -> str:
    index, _, rest = key.partition(".")
    return f"{child_names[int(index)]}.{rest}" if rest else child_names[int(index)]
