"""Smoke test of eval/bench_memory_format.py: both layouts are timed, each on weights and inputs of its own
layout, and the speedup is their ratio."""

import importlib.util
import json
from pathlib import Path

import torch

BENCH = Path(__file__).resolve().parents[2] / "eval" / "bench_memory_format.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_memory_format", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_the_memory_format_benchmark_times_both_layouts(tmp_path):
    bench = _bench()
    out = tmp_path / "formats.json"
    bench.main(["--image_size=32", "--repeats=1", f"--out={out}"])
    result = json.loads(out.read_text())
    for section in ("dino_step_s", "features_layer2_batch1_s", "features_layer2_batch64_s"):
        times = result[section]
        assert times["contiguous"] > 0 and times["channels_last"] > 0
        assert times["speedup"] == times["contiguous"] / times["channels_last"]
    # The baseline is a plain torchvision trunk, not ResNetTrunk, which always runs channels_last.
    conv = bench.plain_trunk("resnet18", "layer2")[0].weight
    assert conv.is_contiguous() and not conv.is_contiguous(memory_format=torch.channels_last)
