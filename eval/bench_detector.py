"""Detector speed on this machine: single-frame scoring fps, faiss query time on a 100k bank, and the
chunked exact search against scikit-learn's NearestNeighbors (what the paper's code used), side by side.

    uv run python eval/bench_detector.py [--threads 1] [--bank-size 100000] [--dim 512] [--out FILE.json]

Banks are synthetic but shaped like rollout features (smooth trajectories around episode centres,
queries at unseen times of the same trajectories): i.i.d. Gaussian points would be a worst case for
approximate indices that no camera produces. Scoring is timed at 1 and 2 torch threads because on a
loaded 2-core machine one thread is faster for batch-1 inference.
"""

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch
from sklearn.neighbors import NearestNeighbors

from safety_layer.detector.backbone import build_backbone, feature_dim
from safety_layer.detector.bank import MemoryBank
from safety_layer.detector.detector import AnomalyDetector


def timed(fn, repeats: int, warmup: int) -> float:
    """Median seconds per call."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench_scoring(arch: str, feature_layer: str, image_size: int, frame_hw: int, bank_size: int,
                  repeats: int, warmup: int, batch_size: int) -> dict:
    torch.manual_seed(0)
    bank = MemoryBank.from_raw_features(torch.randn(bank_size, feature_dim(arch, feature_layer)))
    det = AnomalyDetector(build_backbone(arch, "random", feature_layer=feature_layer), bank, arch=arch,
                          camera_key="observation.images.wrist", frame_hw=(frame_hw, frame_hw), image_size=image_size)
    frame = np.random.default_rng(0).integers(0, 256, (1, frame_hw, frame_hw, 3), dtype=np.uint8)
    batch = np.repeat(frame, batch_size, axis=0)
    single = timed(lambda: det.score(frame), repeats, warmup)
    batched = timed(lambda: det.score(batch), max(1, repeats // 10), warmup)
    return {"arch": arch, "feature_layer": feature_layer, "image_size": image_size, "bank_size": bank_size,
            "single_frame_ms": 1e3 * single, "single_frame_fps": 1.0 / single,
            f"batch{batch_size}_fps": batch_size / batched}


def trajectory_features(n: int, dim: int, n_queries: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(bank, queries): n points on 200-frame smooth trajectories, queries between their frames."""
    rng = np.random.default_rng(seed)
    n_traj, length = max(1, n // 200), 200
    centres = rng.standard_normal((n_traj, dim)).astype(np.float32)
    directions = rng.standard_normal((n_traj, 3, dim)).astype(np.float32) * 0.5
    phases = rng.uniform(0, 2 * np.pi, (n_traj, 3))

    def points(traj: np.ndarray, t: np.ndarray) -> np.ndarray:
        waves = np.sin(t[:, None] * np.array([1.0, 2.3, 3.7]) + phases[traj])  # (m, 3)
        noise = rng.standard_normal((len(t), dim)).astype(np.float32) * 0.05
        return centres[traj] + np.einsum("mk,mkd->md", waves, directions[traj]) + noise

    t_bank = np.tile(np.linspace(0, 2 * np.pi, length), n_traj)[:n]
    bank = points(np.repeat(np.arange(n_traj), length)[:n], t_bank)
    q_traj = rng.integers(0, n_traj, n_queries)
    queries = points(q_traj, rng.uniform(0, 2 * np.pi, n_queries))
    return bank.astype(np.float32), queries.astype(np.float32)


def bench_bank(bank_size: int, dim: int, n_queries: int, repeats: int, warmup: int) -> dict:
    bank_np, queries_np = trajectory_features(bank_size, dim, n_queries)
    raw, queries_raw = torch.from_numpy(bank_np), torch.from_numpy(queries_np)
    out = {"bank_size": bank_size, "dim": dim, "n_queries": n_queries}
    exact = MemoryBank.from_raw_features(raw)
    queries = exact.normalize(queries_raw)
    one = queries[:1]
    out["exact_torch_single_query_ms"] = 1e3 * timed(lambda: exact.search(one), repeats, warmup)
    out["exact_torch_batch_ms_per_query"] = 1e3 * timed(lambda: exact.search(queries), max(1, repeats // 10),
                                                        warmup) / n_queries
    for index in ("flat", "hnsw", "ivf"):
        t0 = time.perf_counter()
        bank = MemoryBank(exact.features, exact.mean, exact.std, index_type=index)
        build = time.perf_counter() - t0
        out[f"faiss_{index}_build_s"] = build
        out[f"faiss_{index}_single_query_ms"] = 1e3 * timed(lambda b=bank: b.search(one), repeats, warmup)
        approx = bank.search(queries)
        out[f"faiss_{index}_recall_at_1"] = float(np.isclose(approx, exact.search(queries), rtol=1e-4, atol=1e-3).mean())
    return out


def bench_exact_vs_sklearn(bank_size: int, dim: int, n_queries: int, repeats: int, warmup: int) -> dict:
    """Same bank, same queries: the paper's NearestNeighbors(n_neighbors=5) vs the chunked matmul (k=1)."""
    bank, queries = trajectory_features(bank_size, dim, n_queries, seed=1)
    nn5 = NearestNeighbors(n_neighbors=5).fit(bank)
    batch_repeats, batch_warmup = max(1, repeats // 10), min(warmup, 1)
    t_sklearn = timed(lambda: nn5.kneighbors(queries), batch_repeats, batch_warmup)
    t_sklearn_single = timed(lambda: nn5.kneighbors(queries[:1]), repeats, warmup)
    torch_bank = MemoryBank(torch.from_numpy(bank), torch.zeros(dim), torch.ones(dim) - 1e-8)
    tq = torch.from_numpy(queries)
    t_torch = timed(lambda: torch_bank.search(tq), batch_repeats, batch_warmup)
    t_torch_single = timed(lambda: torch_bank.search(tq[:1]), repeats, warmup)
    agree = np.allclose(nn5.kneighbors(queries)[0][:, 0], torch_bank.search(tq)[:, 0].numpy(), rtol=1e-3, atol=1e-3)
    return {"bank_size": bank_size, "dim": dim, "n_queries": n_queries, "results_agree": bool(agree),
            "sklearn_batch_s": t_sklearn, "torch_chunked_batch_s": t_torch, "speedup_batch": t_sklearn / t_torch,
            "sklearn_single_query_ms": 1e3 * t_sklearn_single, "torch_single_query_ms": 1e3 * t_torch_single,
            "speedup_single_query": t_sklearn_single / t_torch_single}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1, help="for the bank benchmarks")
    parser.add_argument("--bank-size", type=int, default=100_000)
    parser.add_argument("--dim", type=int, default=512)
    parser.add_argument("--queries", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=50, help="timed calls per measure (batches: a tenth)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed calls before each measure")
    parser.add_argument("--scoring-bank-size", type=int, default=5000, help="the scoring benchmark's bank")
    parser.add_argument("--batch-size", type=int, default=32, help="frames per batch in the scoring benchmark")
    parser.add_argument("--out", type=Path, default=None, help="also write the results to this JSON file")
    args = parser.parse_args(argv)
    import faiss

    scoring = []
    for threads in (1, 2):
        torch.set_num_threads(threads)
        # The paper's final-stage features at 96 px, and cpu-small's layer2 features at 128 px.
        for feature_layer, image_size in (("layer4", 96), ("layer4", 128), ("layer2", 128)):
            scoring.append({"threads": threads,
                            **bench_scoring("resnet18", feature_layer, image_size, 128, args.scoring_bank_size,
                                            args.repeats, args.warmup, args.batch_size)})
    torch.set_num_threads(args.threads)
    faiss.omp_set_num_threads(args.threads)
    results = {
        "machine": {"platform": platform.platform(), "bank_threads": args.threads, "torch": torch.__version__,
                    "faiss": faiss.__version__, "load_average_at_start": os.getloadavg()},
        "scoring": scoring,
        "bank": bench_bank(args.bank_size, args.dim, args.queries, args.repeats, args.warmup),
        "exact_vs_sklearn": [bench_exact_vs_sklearn(n, args.dim, args.queries, args.repeats, args.warmup)
                             for n in sorted({min(5000, args.bank_size), args.bank_size})],
    }
    text = json.dumps(results, indent=2)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
