"""torchvision ResNet trunks (pooled, fc removed) used as the detector's feature extractor.

DINO trains the whole trunk on its final pooled output; the memory bank may instead use the pooled
output of an earlier stage (PatchCore's practice: mid-level features keep more of the local
appearance that anomalies change, and scoring stops there, which is cheaper).
"""

from pathlib import Path

import torch
import torchvision
from safetensors.torch import load_file
from torch import nn

FEATURE_LAYERS = ("layer1", "layer2", "layer3", "layer4")
_STAGE_DIMS = {"resnet18": (64, 128, 256, 512), "resnet34": (64, 128, 256, 512), "resnet50": (256, 512, 1024, 2048)}
FEATURE_DIMS = {arch: dims[-1] for arch, dims in _STAGE_DIMS.items()}  # the final stage, which DINO trains on


def _check_feature_layer(feature_layer: str) -> int:
    if feature_layer not in FEATURE_LAYERS:
        raise ValueError(f"unknown feature layer {feature_layer!r}; choose one of {FEATURE_LAYERS}")
    return FEATURE_LAYERS.index(feature_layer)


def feature_dim(arch: str, feature_layer: str = "layer4") -> int:
    """Width of the pooled features of `feature_layer` in `arch`."""
    return _STAGE_DIMS[arch][_check_feature_layer(feature_layer)]


INITS = ("random", "imagenet", "file")


class ResNetTrunk(nn.Module):
    """ResNet up to global average pooling: (B, 3, S, S) -> (B, 512 or 2048) for DINO; `features`
    pools the output of `feature_layer` instead, running the network only that far."""

    def __init__(self, resnet: torchvision.models.ResNet, feature_layer: str = "layer4"):
        super().__init__()
        self.body = nn.Sequential(*list(resnet.children())[:-1])
        self.feature_layer = feature_layer
        # body = conv1, bn1, relu, maxpool, layer1..layer4, avgpool
        self._feature_end = 4 + _check_feature_layer(feature_layer) + 1
        # channels_last: oneDNN's convolutions ran a DINO step 1.2x and the pooled-feature pass 1.25-1.3x
        # faster than in the default layout on this CPU (docs/decisions/0033-channels-last.md).
        self.to(memory_format=torch.channels_last)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x.contiguous(memory_format=torch.channels_last)).flatten(1)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        return self.feature_map(x).mean(dim=(2, 3))

    def feature_map(self, x: torch.Tensor) -> torch.Tensor:
        """`feature_layer`'s spatial output before pooling, (B, C, h, w): the patches of an anomaly map."""
        return self.body[: self._feature_end](x.contiguous(memory_format=torch.channels_last))


def build_backbone(
    arch: str = "resnet18", init: str = "random", weights_path: str | None = None, feature_layer: str = "layer4"
) -> ResNetTrunk:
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
        return ResNetTrunk(resnet, feature_layer)
    resnet = constructor(weights=None)
    if init == "file":
        if not weights_path:
            raise ValueError("backbone.init=file needs backbone.weights_path (a .safetensors state dict)")
        load_weights_file(resnet, Path(weights_path))
    return ResNetTrunk(resnet, feature_layer)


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
