"""Smoke test of eval/bench_fail_safe_overhead.py: it runs both conditions and reports the difference."""

import importlib.util
import json
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "eval" / "bench_fail_safe_overhead.py"


def test_the_overhead_benchmark_times_the_checks_on_and_off(tmp_path):
    spec = importlib.util.spec_from_file_location("bench_fail_safe_overhead", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "overhead.json"
    result = bench.main(["--steps=40", "--blocks=2", f"--output={out}"])
    assert json.loads(out.read_text()) == result and result["steps_per_condition"] == 40
    on, off = result["monitor_ms_per_step"]["checks_on"], result["monitor_ms_per_step"]["checks_off"]
    assert on > 0 and off > 0 and result["ratio_on_over_off"] == on / off
    assert result["watchdog_handoff_ms_per_call"] > 0 and result["clamped_steps_on"] > 0
