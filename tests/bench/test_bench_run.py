"""safety-bench end to end on the reach env: the report, shards over two workers merged back, resume
after an interruption, and bad input refused before any episode runs."""

import json
import logging
import shutil
from pathlib import Path

import pytest
from bench_kit import bench_argv, write_protocol

from safety_layer.cli.bench import main, run
from safety_layer.evaluation.bench import run as bench_run
from safety_layer.evaluation.bench.protocol import file_sha256


@pytest.fixture(scope="module")
def full(kit, tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("full")
    return out, run(bench_argv(kit, out, "--workers=1"))


def test_the_console_script_exits_0_after_a_finished_run(full, kit, tmp_path):
    # `sys.exit(main())` of the console script: a returned report would be an exit status of 1.
    copy = tmp_path / "copy"
    shutil.copytree(full[0], copy)
    assert main(bench_argv(kit, copy, "--workers=1")) is None  # every unit finished: it rewrites the report
    assert (copy / "report.md").is_file()


def same(a, b) -> bool:
    """Equal as JSON text (a rate over no episodes is NaN, which equals nothing as a float)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def per_episode(out: Path) -> dict:
    """The per-episode files without wall times (which no two runs share)."""
    return {str(p.relative_to(out)): [{k: v for k, v in e.items() if not k.endswith("_s")} for e in json.loads(p.read_text())]
            for p in sorted((out / "per_episode").glob("*/*.json"))}


def test_the_report_holds_every_condition_with_intervals_paired_tests_and_its_provenance(full, kit):
    out, report = full
    assert same(json.loads((out / "report.json").read_text()), report)
    assert report["protocol"]["sha256"] == file_sha256(kit["protocol"]) and report["split"] == "dev"
    assert report["command"].startswith("safety-bench --protocol=") and report["commit"]
    occluder = report["suites"]["occluder"]["conditions"]
    assert list(occluder) == ["no_layer", "gripper_filter", "layer", "oracle", "blind"]
    assert report["suites"]["occluder"]["seeds"] == [100, 101]
    for name, row in occluder.items():
        assert row["success"]["n"] == 2 and len(row["success"]["ci95_pc"]) == 2
        assert (row["vs_no_layer"] is None) == (name == "no_layer")
        assert "tight_budget" in row  # the occluder suite asks for it
    # Without the layer nothing alarms; the detector and the oracle catch every occluded lens, the oracle
    # on the onset frame itself.
    assert occluder["no_layer"]["rollout_tpr"]["k"] == 0
    # What each layer episode saw, should it miss (a flake under a loaded full run was never reproduced).
    seen = [{k: e[k] for k in ("seed", "steps", "gt_onset_step", "alarm_transitions", "fail_safe_kinds")}
            for e in json.loads((out / "per_episode" / "occluder" / "layer.json").read_text())]
    assert occluder["layer"]["rollout_tpr"]["k"] == occluder["oracle"]["rollout_tpr"]["k"] == 2, seen
    assert occluder["oracle"]["detection_steps_median"] == 0.0
    assert occluder["layer"]["balanced_accuracy"] is not None  # its nominal TNR is measured too
    assert "occluder" in report["detector_share"]
    episodes = json.loads((out / "per_episode" / "occluder" / "layer.json").read_text())
    assert [e["seed"] for e in episodes] == [100, 101]
    assert occluder["layer"]["success"]["k"] == sum(e["success"] for e in episodes)
    md = (out / "report.md").read_text()
    assert "## Suite `occluder`" in md and "| gripper_filter |" in md and "Tight budget" in md
    assert report["protocol"]["sha256"] in md and "Detector's share of the gain" in md
    # Table V for the conditions with a ladder, none for the bare policy.
    assert occluder["layer"]["stages"]["ER1"]["attempts"] >= 2 and occluder["no_layer"]["stages"] == {}
    assert "Recovery stages (Table V)" in md and "| ER1 | " in md
    assert all((out / "plots" / f"{k}.png").stat().st_size > 1000 for k in ("success", "safe_endings"))


def test_shards_on_two_workers_merge_into_the_one_worker_report(full, kit, tmp_path):
    out, report = full
    a, b, merged = tmp_path / "a", tmp_path / "b", tmp_path / "merged"
    assert run(bench_argv(kit, a, "--workers=2", "--shard=0/2")) is None  # shard 1 is missing here
    assert run(bench_argv(kit, b, "--workers=2", "--shard=1/2")) is None
    again = run(["merge", str(a), str(b), f"--output_dir={merged}"])
    assert same(again["suites"], report["suites"]) and same(again["detector_share"], report["detector_share"])
    assert per_episode(merged) == per_episode(out)
    assert " ; " in again["command"]  # both machines' commands
    with pytest.raises(SystemExit, match="only shards of the same protocol"):
        other = tmp_path / "other"
        other.mkdir()
        (other / "run.json").write_text(json.dumps({**json.loads((a / "run.json").read_text()), "identity": {}}))
        run(["merge", str(a), str(other), f"--output_dir={tmp_path / 'x'}"])


def test_an_interrupted_run_keeps_its_finished_units_and_a_rerun_skips_them(full, kit, tmp_path, monkeypatch, caplog):
    out, report = full
    first = tmp_path / "first"
    writes = []
    real_write = bench_run.write_unit

    def interrupted(*args):
        if len(writes) == 3:
            raise KeyboardInterrupt
        real_write(*args)
        writes.append(args[:4])

    monkeypatch.setattr(bench_run, "write_unit", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run(bench_argv(kit, first, "--workers=1"))
    monkeypatch.setattr(bench_run, "write_unit", real_write)
    files = sorted((first / "shards").glob("*/*"))
    assert len(files) == 3 and all(json.loads(p.read_text())["episodes"] for p in files)  # whole, no partial file
    stamps = {p: p.stat().st_mtime_ns for p in files}
    with caplog.at_level(logging.INFO):
        again = run(bench_argv(kit, first, "--workers=1"))
    assert "13 units to run, 3 already finished" in caplog.text
    assert {p: p.stat().st_mtime_ns for p in files} == stamps
    assert same(again["suites"], report["suites"])


@pytest.mark.parametrize(("extra", "message"), [
    (["--split=val"], "--split=val: unknown split"),
    (["--suites=nominal,paper"], r"--suites: unknown name\(s\) \['paper'\]"),
    (["--conditions=oracel"], r"--conditions: unknown name\(s\) \['oracel'\]"),
    (["--shard=2/2"], "--shard=2/2: the index i must be in 0..n-1"),
    (["--shard=0/3"], "the protocol has 2 shards"),
    (["--seed=5"], "--seed=5: set by the protocol"),
    (["--split=test", "--committed_results=COMMITTED"], r"test seeds overlap committed results: 900-901 in"),
])
def test_bad_input_is_refused_before_any_episode_runs(kit, tmp_path, extra, message):
    committed = tmp_path / "committed"
    committed.mkdir()
    (committed / "RUN.md").write_text("safety-eval --seed=900 --eval.n_episodes=50\n")
    extra = [e.replace("COMMITTED", str(committed)) for e in extra]
    with pytest.raises(SystemExit, match=message):
        run(bench_argv(kit, tmp_path / "out", *extra))
    assert not (tmp_path / "out" / "shards").exists()


def test_a_checkpoint_whose_features_the_env_lacks_is_refused_before_any_episode(kit, tmp_path):
    ckpt = tmp_path / "ckpt"
    shutil.copytree(kit["ckpt"], ckpt)
    config = json.loads((ckpt / "config.json").read_text())
    config["input_features"]["observation.state"]["shape"] = [5]
    (ckpt / "config.json").write_text(json.dumps(config))
    argv = [a if not a.startswith("--policy.path=") else f"--policy.path={ckpt}" for a in bench_argv(kit, tmp_path / "o")]
    with pytest.raises(SystemExit, match=r"observation.state has shape \(5,\) in the checkpoint and \(4,\) in env type"):
        run(argv)
    assert not (tmp_path / "o" / "shards").exists()


def test_an_unknown_anomaly_suite_of_the_env_is_refused_before_any_episode(kit, tmp_path):
    protocol = write_protocol(tmp_path / "p.yaml", env_type="bowl", suites=[
        {"name": "nominal", "conditions": ["no_layer"]}, {"name": "x", "anomalies": "no_such_suite",
                                                          "conditions": ["no_layer"]}])
    argv = [a for a in bench_argv(kit, tmp_path / "o", protocol=protocol) if not a.startswith("--env.type")]
    with pytest.raises(ValueError, match="unknown anomalies.*no_such_suite"):
        run([*argv, "--env.type=bowl", "--env.image_size=32", "--env.render_size=32"])
    assert not (tmp_path / "o" / "shards").exists()
