"""1 vs 2 workers side by side on the same protocol and seeds: identical reports, and the episodes per
minute of each (printed; run with `-s`), the 2-worker run repeated after the workers' forkserver has
started (the first run pays its start-up). Slow: 3 x 64 reach episodes.

    uv run pytest -m slow -s tests/bench/test_throughput.py
"""

import json
import os

import pytest
from bench_kit import bench_argv, write_protocol

from safety_layer.cli.bench import run


@pytest.mark.slow
def test_two_workers_give_the_one_worker_report_and_their_throughput_is_printed(kit, tmp_path):
    protocol = write_protocol(tmp_path / "p.yaml", episodes=16, shard_size=8, suites=[
        {"name": "nominal", "conditions": ["no_layer", "layer"]},
        {"name": "occluder", "anomalies": "occluder", "conditions": ["no_layer", "layer"]}])
    runs = {}
    for i, workers in enumerate((2, 1, 2)):
        runs[workers] = run(bench_argv(kit, tmp_path / f"run{i}", f"--workers={workers}", protocol=protocol))
    assert json.dumps(runs[1]["suites"], sort_keys=True) == json.dumps(runs[2]["suites"], sort_keys=True)
    rate = {w: 60 * r["episodes_run"] / r["episodes_wall_s"] for w, r in runs.items()}
    print(json.dumps({"episodes": runs[1]["episodes_run"], "episodes_per_min": rate, "ratio_2_over_1": rate[2] / rate[1],
                      "load_average": os.getloadavg()}))
