"""Per-patch anomaly maps for a frame member: where in the image a frame differs from nominal.

PatchCore's idea: each location of the trunk's spatial feature map before pooling (the member's feature
layer), averaged over its 3x3 neighbourhood, is a patch feature; its distance to the nearest nominal
patch features is that patch's anomaly. The bank holds z-scored patch features of nominal bank frames,
subsampled at random or by a k-center coreset, searched exactly with faiss. Distances are divided by
`unit`, a high quantile of held-out nominal patches' distances, so a map reads the same for every member:
1 is a patch as unusual as the nominal frames' rarest 1 % (docs/decisions/0027-anomaly-maps.md).
"""

import numpy as np
import torch
import torch.nn.functional as F

from safety_layer.detector.bank import STD_EPS, k_center_greedy

PATCH_BANK_FILE = "patch_bank.safetensors"
SAMPLINGS = ("random", "coreset")
AGGREGATION = 3  # PatchCore's neighbourhood: a patch feature averages its 3x3 locations


def patch_features(feature_maps: torch.Tensor) -> torch.Tensor:
    """(B, C, h, w) spatial features -> (B, h, w, C) patch features, each the mean of its 3x3 neighbourhood."""
    pooled = F.avg_pool2d(feature_maps.float(), AGGREGATION, stride=1, padding=AGGREGATION // 2,
                          count_include_pad=False)
    return pooled.permute(0, 2, 3, 1).contiguous()


class PatchBank:
    """z-scored nominal patch features and the unit their distances are measured in."""

    def __init__(self, features: torch.Tensor, mean: torch.Tensor, std: torch.Tensor, unit: float = 1.0):
        if features.ndim != 2 or features.shape[0] == 0:
            raise ValueError(f"patch bank features must be a non-empty (N, C) matrix, got {tuple(features.shape)}")
        if mean.shape != (features.shape[1],) or std.shape != (features.shape[1],):
            raise ValueError(f"patch bank mean {tuple(mean.shape)} and std {tuple(std.shape)} must be "
                             f"({features.shape[1]},), one value per channel")
        if not (np.isfinite(unit) and unit > 0):
            raise ValueError(f"patch bank unit must be a finite distance > 0, got {unit}")
        self.features = features.float().contiguous()
        self.mean, self.std, self.unit = mean.float(), std.float(), float(unit)
        self._index = None  # built at the first map: loading a detector that never maps costs nothing

    @classmethod
    def build(cls, feature_maps: torch.Tensor, size: int, sampling: str = "random", seed: int = 0) -> "PatchBank":
        """A bank of at most `size` patches of nominal (B, C, h, w) feature maps, drawn at random or as a
        k-center coreset of them (`sampling`); its unit is 1 until `calibrate`."""
        if sampling not in SAMPLINGS:
            raise ValueError(f"unknown patch sampling {sampling!r}; choose one of {SAMPLINGS}")
        patches = patch_features(feature_maps).flatten(0, 2)
        mean, std = patches.mean(0), patches.std(0)
        z = (patches - mean) / (std + STD_EPS)
        if size < len(z):
            keep = (k_center_greedy(z, size, seed=seed) if sampling == "coreset"
                    else torch.randperm(len(z), generator=torch.Generator().manual_seed(seed))[:size])
            z = z[keep]
        return cls(z, mean, std)

    @property
    def dim(self) -> int:
        return self.features.shape[1]

    def __len__(self) -> int:
        return self.features.shape[0]

    def raw_distances(self, feature_maps: torch.Tensor) -> torch.Tensor:
        """(B, C, h, w) spatial features -> (B, h, w) Euclidean distances of each patch to its nearest bank patch."""
        if feature_maps.shape[1] != self.dim:
            raise ValueError(f"feature maps have {feature_maps.shape[1]} channels, the patch bank {self.dim}")
        patches = patch_features(feature_maps.detach())
        queries = ((patches.flatten(0, 2) - self.mean) / (self.std + STD_EPS)).numpy()
        d2, _ = self._faiss_index().search(np.ascontiguousarray(queries, np.float32), 1)
        return torch.from_numpy(np.sqrt(np.maximum(d2[:, 0], 0.0))).view(patches.shape[:3])

    def distances(self, feature_maps: torch.Tensor) -> torch.Tensor:
        """`raw_distances` in units of `unit`."""
        return self.raw_distances(feature_maps) / self.unit

    def calibrate(self, nominal_maps: torch.Tensor, quantile: float) -> None:
        """Sets `unit` to the `quantile` of held-out nominal (B, C, h, w) maps' patch distances."""
        self.unit = float(torch.quantile(self.raw_distances(nominal_maps).flatten().double(), quantile).clamp_min(1e-6))

    def _faiss_index(self):
        if self._index is None:
            import faiss

            self._index = faiss.IndexFlatL2(self.dim)
            self._index.add(np.ascontiguousarray(self.features.numpy(), np.float32))
        return self._index

    def tensors(self) -> dict[str, torch.Tensor]:
        return {"features": self.features, "mean": self.mean, "std": self.std}

    def params(self) -> dict:
        return {"size": len(self), "unit": self.unit, "aggregation": AGGREGATION}
