"""Memory bank of nominal features and nearest-neighbour scoring.

Features are z-scored with the bank's own mean/std (what the paper's code does), so no single
high-variance dimension dominates the Euclidean distance. Exact search is a chunked matrix product
in torch (|q|^2 - 2 q.b + |b|^2): one BLAS call per chunk instead of scikit-learn's per-query
overhead. faiss indices are for banks too large for that.
"""

import math

import numpy as np
import torch

INDEX_TYPES = ("exact", "flat", "ivf", "hnsw")
STD_EPS = 1e-8


def knn_search(
    queries: torch.Tensor, bank: torch.Tensor, k: int = 1, chunk_size: int = 1024, bank_sq_norms=None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact Euclidean distances to the k nearest bank rows, ascending, and their row indices: (Q, k) each."""
    if k > bank.shape[0]:
        raise ValueError(f"k={k} neighbours requested from a bank of {bank.shape[0]} entries")
    if bank_sq_norms is None:
        bank_sq_norms = bank.pow(2).sum(1)
    distances, indices = [], []
    for start in range(0, queries.shape[0], chunk_size):
        q = queries[start : start + chunk_size]
        d2 = q.pow(2).sum(1, keepdim=True) - 2.0 * (q @ bank.T) + bank_sq_norms.unsqueeze(0)
        best, index = d2.min(dim=1, keepdim=True) if k == 1 else d2.topk(k, dim=1, largest=False)
        distances.append(best.clamp_min_(0.0).sqrt_())
        indices.append(index)
    return torch.cat(distances), torch.cat(indices)


def knn_distances(
    queries: torch.Tensor, bank: torch.Tensor, k: int = 1, chunk_size: int = 1024, bank_sq_norms=None
) -> torch.Tensor:
    """Exact Euclidean distances to the k nearest bank rows, ascending: (Q, k)."""
    return knn_search(queries, bank, k, chunk_size, bank_sq_norms)[0]


class MemoryBank:
    """z-scored nominal features plus a search index; the score is the mean distance to k neighbours.

    With `sparse_scaling`, a query whose nearest entry lies where the bank is sparse (that entry's own
    nearest neighbour is farther than the bank's median spacing) has its score scaled down by
    median spacing / that entry's spacing. Nominal views the policy passes quickly (a close-up descent
    into a bowl) are sampled sparsely at 10 fps, so a new one lies far from its nearest entry although
    nothing is wrong; entries in dense regions keep the plain distance.
    """

    def __init__(
        self,
        features: torch.Tensor,
        mean: torch.Tensor,
        std: torch.Tensor,
        index_type: str = "exact",
        k: int = 1,
        ivf_nlist: int | None = None,
        ivf_nprobe: int = 8,
        hnsw_m: int = 32,
        sparse_scaling: bool = False,
        spacing: torch.Tensor | None = None,
    ):
        if index_type not in INDEX_TYPES:
            raise ValueError(f"unknown bank index {index_type!r}; choose one of {INDEX_TYPES}")
        if features.ndim != 2 or features.shape[0] == 0:
            raise ValueError(f"bank features must be a non-empty (N, D) matrix, got {tuple(features.shape)}")
        self.features = features.float().contiguous()
        self.mean, self.std = mean.float(), std.float()
        self.index_type, self.k = index_type, k
        self.ivf_nlist, self.ivf_nprobe, self.hnsw_m = ivf_nlist, ivf_nprobe, hnsw_m
        self._sq_norms = self.features.pow(2).sum(1)
        self._faiss_index = self._build_faiss_index() if index_type != "exact" else None
        self.sparse_scaling = sparse_scaling
        self.spacing = None
        if sparse_scaling:
            if len(self.features) < 2:
                raise ValueError("sparse_scaling needs a bank of at least 2 entries (each entry's spacing is the "
                                 "distance to its nearest other entry)")
            self.spacing = spacing.float() if spacing is not None else self._nearest_other_distances()
            if self.spacing.shape != (len(self.features),):
                raise ValueError(f"bank spacing has shape {tuple(self.spacing.shape)}, expected ({len(self.features)},)")
            self._median_spacing = self.spacing.median()

    @classmethod
    def from_raw_features(cls, raw: torch.Tensor, weights: torch.Tensor | None = None, **kwargs) -> "MemoryBank":
        """z-scores raw features with their own statistics and stores them. `weights` (D,) scale each
        z-scored dimension's share of the distance; they are folded into the stored std, so queries get
        them too."""
        mean, std = raw.mean(0), raw.std(0)
        if weights is not None:
            std = std / weights
        return cls((raw - mean) / (std + STD_EPS), mean, std, **kwargs)

    @property
    def dim(self) -> int:
        return self.features.shape[1]

    def __len__(self) -> int:
        return self.features.shape[0]

    def normalize(self, raw: torch.Tensor) -> torch.Tensor:
        return (raw.float() - self.mean) / (self.std + STD_EPS)

    def score(self, raw: torch.Tensor) -> torch.Tensor:
        """Anomaly score of raw (unnormalised) features: (B, D) -> (B,)."""
        if raw.shape[-1] != self.dim:
            raise ValueError(f"features have dimension {raw.shape[-1]}, the bank has {self.dim}")
        distances, indices = self.search_with_indices(self.normalize(raw))
        scores = distances.mean(1)
        if self.sparse_scaling:
            scores = scores * (self._median_spacing / self.spacing[indices[:, 0]].clamp_min(1e-12)).clamp(max=1.0)
        return scores

    def search(self, queries: torch.Tensor) -> torch.Tensor:
        """Distances to the k nearest entries of already-normalised queries: (B, k)."""
        return self.search_with_indices(queries)[0]

    def search_with_indices(self, queries: torch.Tensor, k: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Distances to the k (default: the bank's k) nearest entries of already-normalised queries and
        their indices: (B, k) each."""
        k = k or self.k
        if self._faiss_index is None:
            return knn_search(queries, self.features, k, bank_sq_norms=self._sq_norms)
        d2, index = self._faiss_index.search(np.ascontiguousarray(queries.detach().cpu().numpy(), np.float32), k)
        return torch.from_numpy(np.sqrt(np.maximum(d2, 0.0))), torch.from_numpy(index)

    def _nearest_other_distances(self) -> torch.Tensor:
        """Each entry's distance to its nearest other entry (its first neighbour is itself)."""
        return self.search_with_indices(self.features, k=2)[0][:, 1]

    def _build_faiss_index(self):
        import faiss

        data = np.ascontiguousarray(self.features.cpu().numpy(), dtype=np.float32)
        if self.index_type == "flat":
            index = faiss.IndexFlatL2(self.dim)
        elif self.index_type == "hnsw":
            index = faiss.IndexHNSWFlat(self.dim, self.hnsw_m)
            index.hnsw.efSearch = max(128, 2 * self.k)
        else:
            nlist = self.ivf_nlist or max(1, min(4096, int(4 * math.sqrt(len(data)))))
            index = faiss.IndexIVFFlat(faiss.IndexFlatL2(self.dim), self.dim, nlist)
            index.train(data)
            index.nprobe = min(self.ivf_nprobe, nlist)
        index.add(data)
        return index

    def tensors(self) -> dict[str, torch.Tensor]:
        spacing = {} if self.spacing is None else {"spacing": self.spacing}
        return {"features": self.features, "mean": self.mean, "std": self.std, **spacing}

    def params(self) -> dict:
        return {"index": self.index_type, "k": self.k, "ivf_nlist": self.ivf_nlist,
                "ivf_nprobe": self.ivf_nprobe, "hnsw_m": self.hnsw_m, "sparse_scaling": self.sparse_scaling,
                "size": len(self)}


def k_center_greedy(features: torch.Tensor, n_select: int, projection_dim: int | None = 128, seed: int = 0):
    """Indices of a k-center coreset: each pick is the point farthest from those picked so far.

    Distances are computed in a random Gaussian projection (Johnson-Lindenstrauss), as PatchCore
    does, which keeps greedy selection O(N * n_select * projection_dim) on wide features.
    """
    n = features.shape[0]
    if n_select >= n:
        return torch.arange(n)
    generator = torch.Generator().manual_seed(seed)
    x = features.float()
    if projection_dim is not None and projection_dim < x.shape[1]:
        proj = torch.randn(x.shape[1], projection_dim, generator=generator) / math.sqrt(projection_dim)
        x = x @ proj.to(x.device)
    first = int(torch.randint(n, (1,), generator=generator))
    selected = [first]
    min_dist = (x - x[first]).pow(2).sum(1)
    for _ in range(n_select - 1):
        nxt = int(min_dist.argmax())
        selected.append(nxt)
        min_dist = torch.minimum(min_dist, (x - x[nxt]).pow(2).sum(1))
    return torch.tensor(selected)
