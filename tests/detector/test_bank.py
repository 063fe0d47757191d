import numpy as np
import pytest
import torch

from safety_layer.detector.bank import MemoryBank, k_center_greedy, knn_distances


@pytest.fixture
def data():
    g = torch.Generator().manual_seed(0)
    return torch.randn(3000, 64, generator=g), torch.randn(700, 64, generator=g) * 1.5


@pytest.mark.parametrize("k", [1, 5])
def test_chunked_exact_search_equals_brute_force(data, k):
    bank, queries = data
    fast = knn_distances(queries, bank, k=k, chunk_size=128)
    brute = torch.cdist(queries.double(), bank.double()).topk(k, dim=1, largest=False).values
    torch.testing.assert_close(fast.double(), brute, atol=1e-3, rtol=1e-4)


@pytest.mark.parametrize("index", ["flat", "ivf", "hnsw"])
def test_faiss_paths_agree_with_exact(data, index):
    raw, queries = data
    exact = MemoryBank.from_raw_features(raw, index_type="exact", k=3)
    approx = MemoryBank.from_raw_features(raw, index_type=index, k=3, ivf_nlist=16, ivf_nprobe=16)
    e, a = exact.score(queries).numpy(), approx.score(queries).numpy()
    if index in ("flat", "ivf"):  # ivf with nprobe == nlist visits every list: exact
        np.testing.assert_allclose(a, e, rtol=1e-4, atol=1e-3)
    else:
        assert np.mean(np.isclose(a, e, rtol=1e-4, atol=1e-3)) > 0.95
        assert (a >= e - 1e-3).all()  # an approximate neighbour is never nearer than the true one


def test_bank_scores_are_in_z_scored_space():
    raw = torch.tensor([[0.0, 0.0], [2.0, 200.0]])
    bank = MemoryBank.from_raw_features(raw)
    # The second dimension's scale (100x) must not dominate: one std along either axis costs the same.
    std = raw.std(0)
    a = bank.score(torch.tensor([[std[0].item(), 0.0]]))
    b = bank.score(torch.tensor([[0.0, std[1].item()]]))
    torch.testing.assert_close(a, b)


def test_k_center_coreset_covers_better_than_random():
    g = torch.Generator().manual_seed(0)
    clusters = torch.randn(20, 32, generator=g) * 10
    x = (clusters[torch.randint(20, (4000,), generator=g)] + torch.randn(4000, 32, generator=g))
    keep = k_center_greedy(x, 40, projection_dim=16)
    assert len(set(keep.tolist())) == 40
    random_keep = torch.randperm(4000, generator=g)[:40]

    def covering_radius(idx):
        return knn_distances(x, x[idx]).max().item()

    assert covering_radius(keep) < covering_radius(random_keep)


def test_bank_rejects_wrong_dims_and_empty_features():
    bank = MemoryBank.from_raw_features(torch.randn(10, 8))
    with pytest.raises(ValueError, match="dimension 4"):
        bank.score(torch.randn(2, 4))
    with pytest.raises(ValueError, match="non-empty"):
        MemoryBank(torch.empty(0, 8), torch.zeros(8), torch.ones(8))


def test_sparse_scaling_discounts_only_queries_whose_neighbour_lies_where_the_bank_is_sparse():
    g = torch.Generator().manual_seed(0)
    dense = torch.randn(400, 2, generator=g) * 0.05  # spacing ~0.005
    sparse = torch.stack([torch.linspace(5.0, 15.0, 6), torch.zeros(6)], 1)  # spacing 2.0
    raw = torch.cat([dense, sparse])
    plain = MemoryBank.from_raw_features(raw)
    scaled = MemoryBank.from_raw_features(raw, sparse_scaling=True)
    median = scaled.spacing.median()
    assert median < 0.1 and scaled.spacing[-6:].min() > 0.5
    tightest = int(scaled.spacing[:400].argmin())
    near_dense = raw[tightest : tightest + 1] + torch.tensor([[0.0, 1e-4]])
    near_sparse = raw[-3:-2] + torch.tensor([[0.0, 0.3]])
    # Dense regions keep the plain distance; a sparse entry's neighbourhood divides it by spacing / median.
    torch.testing.assert_close(scaled.score(near_dense), plain.score(near_dense))
    expected = plain.score(near_sparse) * median / scaled.spacing[-3]
    torch.testing.assert_close(scaled.score(near_sparse), expected)
    assert scaled.score(near_sparse) < plain.score(near_sparse)
    # The stored spacing rebuilds the same bank, and the faiss path gives the same scores.
    rebuilt = MemoryBank(**{k: v for k, v in scaled.tensors().items()}, sparse_scaling=True)
    torch.testing.assert_close(rebuilt.score(near_sparse), scaled.score(near_sparse))
    flat = MemoryBank.from_raw_features(raw, index_type="flat", sparse_scaling=True)
    torch.testing.assert_close(flat.score(torch.cat([near_dense, near_sparse])),
                               scaled.score(torch.cat([near_dense, near_sparse])), atol=1e-4, rtol=1e-4)
    with pytest.raises(ValueError, match="at least 2 entries"):
        MemoryBank.from_raw_features(raw[:1], sparse_scaling=True)
