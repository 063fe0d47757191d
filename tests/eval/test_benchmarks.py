"""Smoke tests of the benchmarks in eval/: each runs end to end at tiny sizes and reports its measures."""

import json
import os

import numpy as np
import pytest
from eval_kit import NEVER_ALARMS

pytest.importorskip("lerobot_env_bowl")


def printed_json(text: str) -> dict:
    """The JSON object a benchmark printed last (libraries may print lines before it)."""
    start = 0 if text.startswith("{") else text.rindex("\n{\n") + 1
    return json.loads(text[start:])


def test_bench_layer_overhead_times_the_bare_policy_and_three_layers(octo_checkpoint, detector_dir,
                                                                     success_model_path, tmp_path, capsys):
    import bench_layer_overhead

    out = tmp_path / "overhead.json"
    bench_layer_overhead.main([f"--policy_path={octo_checkpoint}", f"--detector_path={detector_dir}",
                               f"--success_model_path={success_model_path}", f"--threshold={NEVER_ALARMS}",
                               "--steps=8", "--layer.detection_stride=2", f"--output={out}"])
    result = json.loads(out.read_text())
    assert result == printed_json(capsys.readouterr().out)
    assert result["detection_stride"] == 2  # the --layer.* override reached the preset
    layers = ("layer_concurrent", "layer_concurrent_process", "layer_sequential")
    assert set(result["mean_ms"]) == {"policy", *layers}
    assert all(ms > 0 for ms in result["mean_ms"].values())
    assert all(0 < result["scored_fraction"][name] < 1 for name in layers)  # every 2nd frame scored
    assert all(f"ratio_{name.removeprefix('layer_')}" in result for name in layers)


def test_bench_policy_times_select_action(octo_checkpoint, capsys):
    import bench_policy

    bench_policy.main([f"--policy_path={octo_checkpoint}", "--steps=8"])
    result = printed_json(capsys.readouterr().out)
    assert result["steps"] == 3  # the first 5 calls warm up and are not counted
    assert 0 < result["median_ms"] <= result["p90_ms"]


def test_bench_env_reports_steps_per_second(capsys):
    import bench_env

    cores = os.sched_getaffinity(0)
    try:
        bench_env.main(["--steps=3", "--image_size=32"])
    finally:
        os.sched_setaffinity(0, cores)  # the bench pins itself to one core
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == [
        "steps/s on one core, physics + wrist and scene cameras at 32x32",
        "steps/s on one core, physics only (50 substeps per control step)", "rendering share of a step"]
    assert float(lines[0].rsplit(":", 1)[1]) > 0


def test_bench_env_door_reports_camera_and_state_only_steps_per_second(capsys):
    pytest.importorskip("lerobot_env_door")
    import bench_env

    cores = os.sched_getaffinity(0)
    try:
        bench_env.main(["--env.type=door", "--steps=3", "--image_size=32"])
    finally:
        os.sched_setaffinity(0, cores)  # the bench pins itself to one core
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == [
        "steps/s on one core, door, physics + wrist and scene cameras at 32x32",
        "steps/s on one core, door, state only (obs_type=state, no rendering)", "rendering share of a step"]
    assert float(lines[0].rsplit(":", 1)[1]) > 0 and float(lines[1].rsplit(":", 1)[1]) > 0


def test_bench_detector_times_scoring_and_the_bank(tmp_path, capsys):
    pytest.importorskip("faiss")
    import bench_detector

    out = tmp_path / "detector.json"
    bench_detector.main(["--bank-size=400", "--dim=16", "--queries=8", "--repeats=1", "--warmup=0",
                         "--scoring-bank-size=20", "--batch-size=2", f"--out={out}"])
    result = json.loads(out.read_text())
    assert result == printed_json(capsys.readouterr().out)
    assert len(result["scoring"]) == 6 and all(s["single_frame_fps"] > 0 and s["batch2_fps"] > 0
                                               for s in result["scoring"])
    assert result["bank"]["bank_size"] == 400 and result["bank"]["faiss_flat_recall_at_1"] == 1.0
    assert [r["bank_size"] for r in result["exact_vs_sklearn"]] == [400]
    assert all(r["results_agree"] for r in result["exact_vs_sklearn"])


def test_render_anomalies_writes_one_column_per_type(tmp_path):
    import render_anomalies
    from PIL import Image

    out = tmp_path / "anomalies.png"
    render_anomalies.main([str(out), "--types", "camera_covered", "bowl_removed", "--hold_steps=1"])
    grid = np.asarray(Image.open(out))
    assert grid.shape == (2 * 128, 2 * 128, 3)  # rows: wrist and scene; columns: the two types
    assert not np.array_equal(grid[:, :128], grid[:, 128:])


@pytest.mark.parametrize("script", ["bench_env", "bench_policy", "bench_detector", "bench_layer_overhead",
                                    "pooled_table", "render_anomalies"])
def test_every_script_explains_its_arguments(script, capsys):
    module = __import__(script)
    with pytest.raises(SystemExit) as exit_info:
        module.main(["--help"])
    assert exit_info.value.code == 0
    assert module.__doc__.splitlines()[0] in capsys.readouterr().out
