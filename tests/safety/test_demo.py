"""safety-demo orchestration: each step reads what the one before wrote, finished steps are cached, and
the end names the instructive episodes of its bench run with the commands that open them."""

import json
import time
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from safety_layer.cli.demo import parse_config
from safety_layer.configs import preset_dir
from safety_layer.demo import pipeline
from safety_layer.demo.config import DemoConfig
from safety_layer.demo.instructive import pick_instructive
from safety_layer.demo.table import demo_table
from safety_layer.detector.splits import split_episodes
from safety_layer.evaluation.bench.protocol import load_protocol
from safety_layer.evaluation.bench.report import write_report

UNSAFE = ["wrong_bowl", "table", "fell_off_table"]


def episode(seed: int, success: bool, outcome: str = "", anomalous: bool = False, alarm: int | None = None,
            stages: list[str] | None = None, false_onsets: int = 0) -> dict:
    return {"seed": seed, "success": success, "outcome": outcome or ("success" if success else "table"),
            "steps": 40, "gt_anomalous": anomalous, "gt_onset_step": 5 if anomalous else None,
            "detection_delay_steps": None if alarm is None or not anomalous else max(alarm - 5, 0),
            "first_alarm_step": alarm, "gt_cleared_step": 30 if anomalous else None, "first_release_step": None,
            "false_alarm_onsets": false_onsets, "anomaly_types": ["bowl_covered"] if anomalous else [],
            "stages_run": stages or [], "first_alarm_cameras": ["observation.images.wrist"] if alarm else [],
            "stage_attempts": {s: (stages or []).count(s) for s in ("ER1", "ER2", "ER3", "GIVE_UP")},
            "last_stage": (stages or ["NONE"])[-1]}


def write_bench(out: Path) -> dict:
    """A finished demo-v2 bench run of 3 paired seeds: the layer recovers seed 1, gives up on seed 2 (an
    unsafe ending), and alarms falsely on nominal seed 1, which the bare policy won."""
    protocol, path = load_protocol("demo-v2")
    units = {
        (0, "nominal", "no_layer"): [episode(0, True), episode(1, True), episode(2, False)],
        (0, "nominal", "layer"): [episode(0, True), episode(1, False, "timeout", alarm=3, stages=["ER1"], false_onsets=1),
                                  episode(2, False)],
        (0, "paper", "no_layer"): [episode(0, True, anomalous=True), episode(1, False, anomalous=True),
                                   episode(2, False, anomalous=True)],
        (0, "paper", "layer"): [episode(0, True, anomalous=True, alarm=6, stages=["ER1"]),
                                episode(1, True, anomalous=True, alarm=6, stages=["ER1", "ER3"]),
                                episode(2, False, "wrong_bowl", anomalous=True, alarm=7, stages=["ER1", "GIVE_UP"])],
        (0, "paper", "blind"): [episode(0, True, anomalous=True), episode(1, False, anomalous=True),
                                episode(2, False, anomalous=True)],
    }
    meta = {"protocol": {"name": protocol.name, "version": 1, "file": str(path), "sha256": "x"}, "split": "dev",
            "commit": "c", "command": "safety-bench ...", "fps": 10}
    return write_report(out, protocol, units, meta)


def test_the_steps_chain_outputs_to_inputs_and_the_evaluation_is_a_paired_bench(tmp_path):
    cfg = parse_config([f"--output_dir={tmp_path}"])
    steps = pipeline.build_steps(cfg)
    assert [s.name for s in steps][:6] == ["record expert demos", "train the policy", "record nominal policy rollouts",
                                           "record anomalous policy rollouts", "train the detector",
                                           "fit the success model"]
    policy = f"--policy.path={(tmp_path / 'policy/checkpoints/last/pretrained_model').resolve()}"
    bench = steps[-1].command
    assert policy in steps[2].command and policy in bench
    assert f"--detector.path={(tmp_path / 'detector').resolve()}" in bench
    assert "--split=dev" in bench and f"--protocol={preset_dir('bench') / 'demo-v2.yaml'}" in bench
    assert f"--dataset.root={(tmp_path / 'datasets/expert').resolve()}" in steps[1].command
    # Presets by name resolve to the shipped files, so the demo runs from any working directory; the
    # recipe's own schedule unless policy_steps is given.
    assert f"--config_path={preset_dir('policy').resolve() / 'act-cpu-fast.yaml'}" in steps[1].command
    assert all("--env.target_colour=blue" in s.command for s in (steps[0], steps[2], steps[3], steps[-1]))
    assert not any(a.startswith("--steps=") for a in steps[1].command)
    shorter = pipeline.build_steps(parse_config([f"--output_dir={tmp_path}", "--policy_steps=50"]))
    assert "--steps=50" in shorter[1].command  # ACT has no LR schedule to shorten with it
    assert not any(a.startswith("--policy.scheduler_decay_steps") for a in shorter[1].command)
    octo = pipeline.build_steps(parse_config([f"--output_dir={tmp_path}", "--policy_steps=50", "--policy_config=octo-cpu-small"]))
    assert {"--steps=50", "--policy.scheduler_decay_steps=50"} <= set(octo[1].command)
    assert all(s.estimate_s > 0 for s in steps)


def test_the_full_preset_is_the_reported_schedule_and_flags_override_it(tmp_path):
    cfg = parse_config(["--preset=full", "--workers=3"])
    assert (cfg.policy_config, cfg.n_expert_episodes, cfg.detector_config) == ("octo-cpu-small", 200, "cpu-small-bowl")
    assert cfg.protocol == "bowl-v1" and cfg.workers == 3
    bench = pipeline.build_steps(cfg)[-1].command
    assert "--suites=nominal,paper" in bench and "--workers=3" in bench
    with pytest.raises(FileNotFoundError, match="small"):
        parse_config(["--preset=no-such-schedule"])


def test_an_operating_point_the_demo_cannot_evaluate_at_fails_before_anything_runs():
    assert parse_config(["--detector_threshold=conformal"]).detector_threshold == "conformal"
    with pytest.raises(ValueError, match="--detector_threshold='max_f1'.*conformal or conformal_rollout"):
        parse_config(["--detector_threshold=max_f1"])
    with pytest.raises(ValueError, match="--detector_rollout_false_alarm_rate=1.5"):
        parse_config(["--detector_rollout_false_alarm_rate=1.5"])


def test_preset_paths_are_taken_as_given_and_unknown_names_fail_with_the_choices(tmp_path, monkeypatch):
    recipe = tmp_path / "my-policy.yaml"
    recipe.write_text("steps: 10\n")
    monkeypatch.chdir(tmp_path)
    steps = pipeline.build_steps(DemoConfig(output_dir=tmp_path / "out", policy_config="my-policy.yaml"))
    assert f"--config_path={recipe.resolve()}" in steps[1].command
    assert steps[1].estimate_s == 10 * 0.5  # a recipe without a policy type: the default per-step estimate
    with pytest.raises(FileNotFoundError, match="octo-cpu-small"):
        pipeline.build_steps(DemoConfig(output_dir=tmp_path / "out", policy_config="no-such-recipe"))


def test_finished_steps_are_cached_and_the_end_names_the_episodes_to_open(tmp_path, monkeypatch, capsys):
    cfg = DemoConfig(output_dir=tmp_path)
    for step in pipeline.build_steps(cfg)[:5]:  # pretend an earlier run got as far as the detector
        step.output.mkdir(parents=True)
        (step.output / ".demo_done").write_text("1 s\n")
    monkeypatch.setattr(pipeline, "_successful_rollout_lengths", lambda data: np.array([30]))
    ran, envs = [], []

    class FakeProcess:  # runs the command's effect at once
        def __init__(self, command, env=None):
            ran.append(command)
            envs.append(env)
            self.args, self.returncode = command, 0
            out = Path(next(a.split("=", 1)[1] for a in command if a.startswith("--output_dir=")))
            out.mkdir(parents=True, exist_ok=True)
            if "safety-bench" in command[0]:
                write_bench(out)

        def wait(self):
            time.sleep(0.1)  # the command runs for a while
            return self.returncode

        def poll(self):
            return self.returncode

    monkeypatch.setattr(pipeline.subprocess, "Popen", FakeProcess)
    summary = pipeline.run_demo(cfg)
    assert len(ran) == 2 + 3  # success model, bench, three replays; nothing before them re-ran
    # One policy success (< min_policy_successes): the success model falls back to the expert demos.
    assert any(a.startswith("--dataset.repo_id=local/demo_expert") for a in ran[0])
    replays = ran[2:]
    assert [next(a for a in r if a.startswith("--seed=")) for r in replays] == ["--seed=1", "--seed=2", "--seed=1"]
    assert "--anomalies=paper" in replays[0] and not any(a.startswith("--anomalies") for a in replays[2])
    assert all("--rerun=true" in r and "--eval.n_episodes=1" in r for r in replays)
    # The bench and the replays judge at the same operating point, the demo's per-episode one.
    assert all("--detector.threshold=conformal_rollout" in r for r in ran[1:])
    assert f"rerun {(tmp_path / 'episodes/recovered/rerun/episode_000.rrd').resolve()}" in summary
    assert "layer gains +33 points over no layer and +33 over a blind pause" in summary
    assert (tmp_path / "summary.md").read_text() == summary
    # Each replay's recorded wall time includes its wait (0.1 s here), though they ran at once.
    assert all(float((d / ".demo_done").read_text().split()[0]) >= 0.1 for d in (tmp_path / "episodes").iterdir())
    assert "[safety-demo 6/7] fit the success model; elapsed" in capsys.readouterr().out
    assert envs[:2] == [None] * 2  # one step at a time: each process picks its own threads
    assert all(env["OMP_NUM_THREADS"] == "1" for env in envs[2:])  # the replays run at once


def test_the_two_rollout_recordings_run_at_once_on_one_thread_each_and_a_failure_stops_the_demo(tmp_path, monkeypatch):
    steps = pipeline.build_steps(DemoConfig(output_dir=tmp_path))
    assert [[steps[i].name for i in g] for g in pipeline._groups(steps)][2] == [
        "record nominal policy rollouts", "record anomalous policy rollouts"]
    started = []

    terminated = []

    class FakeProcess:  # the anomalous recording fails at once; the nominal one is still running then
        def __init__(self, command, env=None):
            started.append((Path(command[0]).name, (env or {}).get("OMP_NUM_THREADS")))
            self.args = command
            self.returncode = 1 if "--policy.path" in " ".join(command) and "anomal" in " ".join(command) else 0
            self.running = "datasets/nominal" in " ".join(command)

        def wait(self):
            return self.returncode

        def poll(self):
            return None if self.running else self.returncode

        def terminate(self):
            terminated.append(self.args)

    monkeypatch.setattr(pipeline.subprocess, "Popen", FakeProcess)
    with pytest.raises(pipeline.subprocess.CalledProcessError):
        pipeline.run_steps(steps)
    assert started[:2] == [("bowl-record", None), ("lerobot-train", None)]
    assert started[2:] == [("bowl-record", "1")] * 2  # both started before either ended
    assert not steps[3].done() and not steps[4].done()
    assert len(terminated) == 1 and "datasets/nominal" in " ".join(terminated[0])  # stopped, not left running


def test_the_instructive_episodes_are_a_recovery_a_failure_after_an_alarm_and_a_false_alarm(tmp_path):
    write_bench(tmp_path)
    picks = pick_instructive(tmp_path, "paper", "nominal", UNSAFE)
    assert [(p.kind, p.suite, p.seed) for p in picks] == [
        ("recovered", "paper", 1), ("not_recovered", "paper", 2), ("false_alarm", "nominal", 1)]
    assert "ER1 -> ER3, then success; without the layer: table" in picks[0].why
    assert picks[1].why.endswith("ended wrong_bowl")
    assert "1 false alarm(s), first at step 3" in picks[2].why
    assert pick_instructive(tmp_path / "empty", "paper", "nominal", UNSAFE) == []


def test_the_table_gives_each_condition_with_intervals_and_the_paired_test(tmp_path):
    table = demo_table(write_bench(tmp_path), "nominal", "paper")
    rows = {line.split(" | ")[0].strip("| "): line for line in table.splitlines() if line.startswith("| ")}
    assert rows["no_layer"].startswith("| no_layer | 2/3 (67 %") and "1/3 (33 %" in rows["no_layer"]
    assert "+1/−0, p=1" in rows["layer"]  # paper: the layer won seed 1 back, lost none
    assert rows["blind"].split(" | ")[1] == "–"  # blind runs on the anomalies only
    assert "reaches 1.00x nominal" in table


def test_detector_bank_takes_the_policy_rollouts_only_when_enough_succeeded(tmp_path, monkeypatch):
    detector_step = next(s for s in pipeline.build_steps(DemoConfig(output_dir=tmp_path))
                         if s.name == "train the detector")
    rollouts = f"--rollouts.root={(tmp_path / 'datasets/nominal').resolve()}"
    # The demo's 2 % per-frame rate needs 49 calibration frames and its 10 % per-episode rate 9 episodes,
    # from the held-out half: 18 successful rollouts of 30 frames can certify both; 17 hold out 8
    # episodes; 18 of 5 frames hold out 45 frames (a fresh-clone demo once failed on 41); 1 cannot split.
    for lengths, uses_rollouts in (([30] * 18, True), ([30] * 17, False), ([5] * 18, False), ([100], False)):
        monkeypatch.setattr(pipeline, "_successful_rollout_lengths", lambda data, n=lengths: np.array(n))
        command = detector_step.command()
        assert f"--dataset.root={(tmp_path / 'datasets/expert').resolve()}" in command
        assert (rollouts in command) == uses_rollouts
        assert "--camera_keys=[observation.images.wrist,observation.images.scene]" in command
        assert "--motion.camera_key=observation.images.scene" in command
        assert {"--threshold.false_alarm_rate=0.02", "--threshold.rollout_false_alarm_rate=0.1"} <= set(command)
    wrist_only = next(s for s in pipeline.build_steps(DemoConfig(
        output_dir=tmp_path, detector_camera_keys=["observation.images.wrist"])) if s.name == "train the detector")
    command = wrist_only.command()
    assert "--camera_key=observation.images.wrist" in command
    assert not any(a.startswith(("--camera_keys", "--motion")) for a in command)


def test_fewest_calibration_frames_bounds_every_split_the_detector_can_make():
    lengths = np.array([12, 40, 25, 31, 18, 60, 22])
    fewest = pipeline.fewest_calibration_frames(lengths, 0.5)
    rng = np.random.default_rng(0)
    held_frames = [lengths[split_episodes(np.arange(len(lengths)), 0.5, rng)[1]].sum() for _ in range(200)]
    assert fewest == 12 + 18 + 22 + 25 == min(held_frames)  # 4 of 7 held out; some split holds the shortest
    assert pipeline.fewest_calibration_frames(np.array([50]), 0.5) == 0


def test_successful_rollout_lengths_are_read_from_the_recorded_dataset(tmp_path):
    features = {"observation.state": {"dtype": "float32", "shape": (3,), "names": None},
                "next.success": {"dtype": "bool", "shape": (1,), "names": None}}
    ds = LeRobotDataset.create(repo_id="local/demo_nominal", fps=10, features=features,
                               root=tmp_path / "nominal", use_videos=False)
    for length, succeeds in ((5, True), (7, False), (3, True)):
        for t in range(length):
            ds.add_frame({"observation.state": np.zeros(3, np.float32),
                          "next.success": np.array([succeeds and t == length - 1]), "task": "t"})
        ds.save_episode()
    ds.finalize()
    assert pipeline._successful_rollout_lengths(tmp_path).tolist() == [5, 3]


def test_the_shipped_demo_protocols_keep_their_seeds_apart_from_the_benchmarks_and_each_other():
    bowl, _ = load_protocol("bowl-v1")
    v1, _ = load_protocol("demo-v1")
    v2, _ = load_protocol("demo-v2")
    for demo in (v1, v2):
        for split in ("dev", "test"):
            assert set(demo.seed_range(split)).isdisjoint(set(bowl.seed_range("dev")) | set(bowl.seed_range("test")))
        assert json.dumps(sorted(c.kind for c in demo.conditions)) == '["blind", "detector", "no_layer"]'
    # demo-v1's dev seeds were looked at while choosing the demo's threshold (0029): v2's are fresh.
    assert set(v2.seed_range("dev")).isdisjoint(set(v1.seed_range("dev")) | set(v1.seed_range("test")))
    assert load_protocol(DemoConfig().protocol)[0].name == "demo-v2"
