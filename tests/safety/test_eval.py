"""`safety-eval` end to end on the reach test env: metrics, tables and one .rrd per episode."""

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from brightness_scorer import BrightnessScorer
from reach_kit import ENV_TYPE, save_checkpoint

from safety_layer.cli.eval import check_policy_path, parse_config
from safety_layer.configs import find_preset
from safety_layer.evaluation.metrics import episode_metrics, safety_metrics
from safety_layer.evaluation.preset import resolve_preset
from safety_layer.evaluation.runner import eval_safety
from safety_layer.evaluation.stats import paired_comparison, wilson_interval
from safety_layer.evaluation.tables import markdown_tables
from safety_layer.step_record import StepRecord

PRESET = {
    "layout": {"ee_pos_state_indices": [0, 1, 2], "translation_action_indices": [0, 1, 2],
               "gripper_action_index": 3, "action_dim": 4, "max_translation_per_step": 0.03, "fps": 10.0,
               "workspace_low": [0.2, -0.3, 0.1], "workspace_high": [0.8, 0.3, 0.5]},
    "recovery": {"er1_hold_s": 1.0, "max_resets": 0},
    "frame_shape": [16, 16, 3],
}
ENTITIES = ["/camera/wrist", "/camera/scene", "/safety/score", "/safety/threshold", "/safety/anomaly",
            "/safety/recovery_stage", "/action/policy", "/action/executed", "/gripper/raw",
            "/gripper/filtered", "/env/anomaly", "/events", "/safety/envelope_clamped"]


def rrd_print(path: Path, *flags: str) -> str:
    """Output of the `rerun rrd print` CLI shipped in rerun-sdk."""
    rerun = Path(sys.executable).parent / "rerun"
    return subprocess.run([str(rerun), "rrd", "print", *flags, str(path)], capture_output=True, text=True,
                          check=True, env={"RERUN_ANALYTICS": "0"}).stdout


def rrd_entities(path: Path) -> dict[str, int]:
    """Entity path -> logged rows (static series styling excluded)."""
    out = rrd_print(path)
    rows: dict[str, int] = {}
    for line in out.splitlines():
        if line.startswith("Chunk(") and " - /" in line and "SeriesLines" not in line:  # skip static styling
            n = int(line.split(" with ")[1].split(" rows")[0])
            entity = line.split(" - ")[1]
            rows[entity] = rows.get(entity, 0) + n
    return rows


def run_cli(monkeypatch, tmp_path, *extra, detector=None, n_episodes=2, seed=0, noise_std=0.0):
    ckpt = save_checkpoint(tmp_path / "ckpt", noise_std)
    preset = tmp_path / "preset.yaml"
    preset.write_text(yaml.safe_dump(PRESET))
    out = tmp_path / "out"
    argv = ["safety-eval", f"--policy.path={ckpt}", f"--env.type={ENV_TYPE}", f"--eval.n_episodes={n_episodes}",
            "--eval.batch_size=1", f"--seed={seed}", f"--output_dir={out}", f"--layer.preset={preset}", *extra]
    monkeypatch.setattr(sys, "argv", argv)
    info = eval_safety(parse_config(), detector=detector)
    assert json.loads((out / "eval_info.json").read_text())["overall"]["pc_success"] == info["overall"]["pc_success"]
    return info, out


def test_eval_with_safety_on_occluder_suite(monkeypatch, tmp_path):
    info, out = run_cli(monkeypatch, tmp_path, "--safety=true", "--anomalies=occluder", "--videos=true",
                        detector=BrightnessScorer(threshold=0.9))
    assert info["overall"]["pc_success"] == 100.0 and info["overall"]["n_episodes"] == 2
    s = info["safety"]
    assert s["stage_attempts"]["ER1"] == 2 and s["stage_cleared"]["ER1"] == 2 and s["stage_successes"]["ER1"] == 2
    assert s["detected_anomalous_episodes"]["k"] == 2 and s["detection_delay_steps"]["values"] == [1, 1]
    assert s["success_by_anomaly_type"]["occluder"]["pc"] == 100.0
    assert s["overhead"]["ratio"] is not None
    ep = info["per_episode"][0]
    assert ep["stages_run"] == ["ER1"] and ep["gt_onset_step"] == 2 and ep["false_alarm_steps"] == 0
    assert ep["outcome"] == "reached" and s["failures_by_outcome"] == {}
    assert len(info["overall"]["video_paths"]) == 2 and Path(info["overall"]["video_paths"][0]).is_file()
    tables = (out / "tables.md").read_text()
    assert "| Execution in anomalous cases with detection and recovery | 100.0% |" in tables
    assert "| Pausing (ER1) | 2 | 2 | 2 |" in tables
    assert "| Giving up, holding still | 0 | 0 | 0 |" in tables and s["stage_attempts"]["GIVE_UP"] == 0

    rrds = sorted(out.glob("**/*.rrd"))
    assert [p.name for p in rrds] == ["episode_000.rrd", "episode_001.rrd"]
    rows = rrd_entities(rrds[0])
    missing = [e for e in ENTITIES if e not in rows]
    assert not missing, f"entities missing from the recording: {missing}"
    steps = ep["steps"]
    assert rows["/events"] == steps and rows["/camera/wrist"] == steps and rows["/action/executed"] == steps
    headers = rrd_print(rrds[0], "-vv")
    assert "index_name: step" in headers and "index_name: sim_time" in headers


def test_eval_detection_stride_flag_overrides_the_preset(monkeypatch, tmp_path):
    scorer = BrightnessScorer(threshold=0.9)
    info, _ = run_cli(monkeypatch, tmp_path, "--safety=true", "--anomalies=occluder", "--layer.detection_stride=2",
                      detector=scorer)
    assert info["safety"]["layer_config"]["detection_stride"] == 2
    # The occluder starts on frame 2, a scheduled one, and is still caught on the next.
    assert info["safety"]["detection_delay_steps"]["values"] == [1, 1]
    with pytest.raises(ValueError, match="detection_stride must be >= 1"):
        run_cli(monkeypatch, tmp_path / "zero", "--safety=true", "--layer.detection_stride=0", detector=scorer)


def test_a_policy_s_own_preset_is_picked_over_the_env_s_and_a_path_or_name_wins(tmp_path, monkeypatch):
    # The shipped ones: on the bowl scene octo scores every second idle frame, the rest is bowl.yaml's,
    # which a policy type without its own file (ACT) gets.
    env_preset = resolve_preset("bowl")
    assert resolve_preset("bowl", None, "octo") == replace(env_preset, detection_stride=2)
    assert resolve_preset("bowl", None, "act") == env_preset
    assert resolve_preset("bowl", "bowl", "octo") == env_preset  # a name given wins
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump(PRESET))
    assert resolve_preset("bowl", tmp_path / "mine.yaml", "octo").layout.action_dim == 4  # and so does a path
    # From any working directory: the presets are package data.
    monkeypatch.chdir(tmp_path)
    assert find_preset("safety", "bowl").is_file() and resolve_preset("bowl", None, "octo").detection_stride == 2
    with pytest.raises(FileNotFoundError, match=r"no safety-layer preset for env type 'no_such_env'.*'bowl_octo'"):
        resolve_preset("no_such_env", None, "octo")
    with pytest.raises(FileNotFoundError, match="no safety preset 'no_such_preset'"):
        resolve_preset("bowl", "no_such_preset")


def test_layer_flags_override_any_preset_field_and_a_bad_field_gets_draccus_s_error(capsys):
    cfg = parse_config([f"--env.type={ENV_TYPE}", "--layer.preset=bowl", "--layer.detection_stride=3",
                        "--layer.recovery.er1_hold_s", "2.5", "--policy.type=_safety_reach_policy"])
    assert cfg.layer.preset == "bowl"
    assert cfg.layer.overrides == ["--detection_stride=3", "--recovery.er1_hold_s", "2.5"]
    layer_cfg = resolve_preset("bowl", cfg.layer.preset, "act", cfg.layer.overrides)
    assert layer_cfg.detection_stride == 3 and layer_cfg.recovery.er1_hold_s == 2.5
    assert layer_cfg.recovery.settle_s == resolve_preset("bowl").recovery.settle_s  # the rest is the preset's
    with pytest.raises(SystemExit):
        resolve_preset("bowl", overrides=["--recovery.er1_hold=2.5"])
    assert "unrecognized arguments: --recovery.er1_hold=2.5" in capsys.readouterr().err
    with pytest.raises(ValueError, match="bowl.yaml .*detection_stride.*Couldn't parse 'two'"):
        resolve_preset("bowl", overrides=["--detection_stride=two"])
    with pytest.raises(SystemExit):  # --help lists every field the namespace takes
        parse_config(["--help"])
    assert "--layer.recovery.er1_hold_s (float)" in capsys.readouterr().out


def test_a_shipped_eval_recipe_is_found_by_name():
    pytest.importorskip("lerobot_env_bowl")
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    cfg = parse_config(["--config_path=bowl_paper_with_layer", "--policy.type=act", "--layer.detection_stride=2"])
    assert (cfg.env.type, cfg.safety, cfg.anomalies, cfg.eval.n_episodes) == ("bowl", True, "paper", 50)
    assert cfg.layer.preset is None and cfg.layer.overrides == ["--detection_stride=2"]
    with pytest.raises(FileNotFoundError, match="no eval preset 'no_such_recipe'"):
        parse_config(["--config_path=no_such_recipe"])


@pytest.mark.parametrize("start_check", ["true", "false"])
def test_eval_start_check_flag_judges_the_first_frame_against_the_detectors_start_level(
        monkeypatch, tmp_path, start_check):
    scorer = BrightnessScorer(threshold=0.9)
    scorer.start_threshold = 0.0  # every first frame is over it: the start check must fire when on
    info, _ = run_cli(monkeypatch, tmp_path, "--safety=true", f"--layer.start_check={start_check}", detector=scorer)
    episodes = info["per_episode"]
    assert info["safety"]["layer_config"]["start_check"] is (start_check == "true")
    if start_check == "true":
        assert all(e["start_check_alarm"] and e["first_alarm_step"] == 0 for e in episodes)
        assert info["safety"]["false_alarms_nominal_episodes"]["k"] == 2
        assert all(e["stages_run"] == ["ER1"] for e in episodes)  # cleared at the all-frames threshold
    else:
        assert not any(e["start_check_alarm"] for e in episodes)
    assert info["overall"]["pc_success"] == 100.0


def test_eval_reports_how_failed_episodes_ended(monkeypatch, tmp_path):
    # Every frame is anomalous and the preset has no ER3: the ladder gives up and holds still until the
    # env's 40 steps are spent.
    info, _ = run_cli(monkeypatch, tmp_path, "--safety=true", detector=BrightnessScorer(threshold=0.0))
    assert info["overall"]["pc_success"] == 0.0
    assert [e["outcome"] for e in info["per_episode"]] == ["step budget spent"] * 2
    assert info["safety"]["failures_by_outcome"] == {"step budget spent": 2}


@pytest.mark.parametrize("paired", [True, False])
def test_paired_episodes_replay_a_stochastic_policys_episode_whatever_ran_before_it(monkeypatch, tmp_path, paired):
    """Episode 1 of a run from seed 0 and episode 0 of a run from seed 1 share the env seed; with paired
    episodes they also share the policy's noise."""
    def last_episode(name, n_episodes, seed):
        info, _ = run_cli(monkeypatch, tmp_path / name, "--safety=false", f"--paired_episodes={paired}",
                          n_episodes=n_episodes, seed=seed, noise_std=0.02)
        assert info["safety"]["paired_episodes"] is paired
        episode = info["per_episode"][-1]
        # what may differ: the index in its run, the recording's path, wall times
        return {k: v for k, v in episode.items() if k not in ("episode_ix", "rrd_path") and not k.endswith("_s")}

    after_another, first = last_episode("after", 2, 0), last_episode("first", 1, 1)
    assert after_another["seed"] == first["seed"] == 1
    differing = sorted(k for k in first if after_another[k] != first[k])
    assert (differing == []) is paired, differing


def test_paired_comparison_counts_discordant_episodes_and_checks_the_pairing():
    def episode(seed, success, steps=30, alarm=None):
        return {"seed": seed, "success": success, "steps": steps, "first_alarm_step": alarm, "fail_safe_steps": 0}

    without = [episode(0, True), episode(1, False), episode(2, False), episode(3, True), episode(4, True)]
    with_layer = [episode(0, True), episode(1, True, 80, alarm=3), episode(2, True, 90, alarm=5),
                  episode(3, False, 200, alarm=1), episode(4, True)]
    c = paired_comparison(without, with_layer)
    assert (c["both"], c["only_treated"], c["only_baseline"], c["neither"]) == (2, 2, 1, 0)
    assert c["mcnemar_p"] == pytest.approx(1.0)  # 2 against 1 discordant pairs: no evidence either way
    assert (c["untouched"], c["untouched_differing"]) == (2, 0)
    # An untouched episode that ended differently means the runs were not paired.
    assert paired_comparison(without, [*with_layer[:4], episode(4, True, steps=31)])["untouched_differing"] == 1
    lopsided = paired_comparison([episode(i, False) for i in range(10)], [episode(i, True, alarm=0) for i in range(10)])
    assert lopsided["mcnemar_p"] == pytest.approx(2 * 0.5 ** 10)
    with pytest.raises(ValueError, match="different episode seeds"):
        paired_comparison(without, with_layer[:4])


def test_eval_without_safety_counts_false_alarm_free_nominal(monkeypatch, tmp_path):
    info, _ = run_cli(monkeypatch, tmp_path, "--safety=false")
    assert info["overall"]["pc_success"] == 100.0
    assert info["safety"]["enabled"] is False and info["safety"]["stage_attempts"] == {}
    assert info["safety"]["false_alarms_nominal_episodes"] == {"n": 2, "k": 0, "pc": 0.0,
                                                               "ci95_pc": pytest.approx([0.0, 65.76], abs=0.01)}
    assert "Nominal execution (without anomalies)" in markdown_tables([info])


def test_anomalies_that_begin_after_the_gripper_opened_are_counted_apart():
    def episode(onset, release, success):
        n = 8
        records = [StepRecord(step=i, sim_time=i / 10) for i in range(n)]
        labels = [onset is not None and i >= onset for i in range(n)]
        released = [release is not None and i >= release for i in range(n)]
        return episode_metrics(records, labels, set(), [0.0] * n, success, 0, None, {}, released)

    episodes = [episode(onset=5, release=3, success=False),  # the object was let go before the anomaly
                episode(onset=3, release=3, success=True),  # same step: the frame already showed it
                episode(onset=2, release=None, success=False),
                episode(onset=None, release=4, success=True)]  # nominal
    assert [e["anomaly_after_release"] for e in episodes] == [True, False, False, False]
    assert [e["first_release_step"] for e in episodes] == [3, 3, None, 4]
    s = safety_metrics(episodes, ladder=None)
    assert s["failures_by_outcome"] == {"": 2}  # episode_metrics' default: the env gave no outcome
    assert (s["anomalies_after_release"]["k"], s["anomalies_after_release"]["n"]) == (1, 3)
    assert (s["success_anomaly_before_release"]["k"], s["success_anomaly_before_release"]["n"]) == (1, 2)
    info = {"overall": {"pc_success": 50.0, "pc_success_ci95": [15.0, 85.0], "n_episodes": 4},
            "safety": {"enabled": False, "anomalies": "paper", **s}}
    assert "1/3 anomalies began after the gripper first opened" in markdown_tables([info])
    assert "success on the other 2: 50.0%" in markdown_tables([info])


def test_eval_er1_hold_and_release_pause_flags_override_the_preset(monkeypatch, tmp_path):
    info, _ = run_cli(monkeypatch, tmp_path, "--safety=true", "--layer.recovery.er1_hold_s=2.5", "--layer.release_pause_s=0.3",
                      detector=BrightnessScorer(threshold=0.9))
    layer_config = info["safety"]["layer_config"]
    assert layer_config["recovery"]["er1_hold_s"] == 2.5 and layer_config["release_pause_s"] == 0.3


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(28, 50)
    assert lo == pytest.approx(0.4231, abs=1e-3) and hi == pytest.approx(0.6882, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


def reach_detector(camera: str, bank_frames: np.ndarray):
    """A real AnomalyDetector (random ResNet-18) whose bank holds nominal reach frames of `camera`."""
    import torch

    from safety_layer.detector import AnomalyDetector
    from safety_layer.detector.backbone import build_backbone
    from safety_layer.detector.bank import MemoryBank

    torch.manual_seed(0)  # a fixed init, whatever the tests before drew from the global RNG
    det = AnomalyDetector(build_backbone("resnet18", "random"), MemoryBank.from_raw_features(torch.zeros(2, 512)),
                          arch="resnet18", camera_key=f"observation.images.{camera}", frame_hw=(16, 16),
                          image_size=32, debounce_n=2, debounce_m=2)
    det.bank = MemoryBank.from_raw_features(det.features(bank_frames))
    return det


def reach_frames(camera: str, n: int) -> np.ndarray:
    from reach_kit import ReachEnv

    env = ReachEnv()
    return np.stack([env.reset(seed=s)[0]["pixels"][camera] for s in range(n)])


def covered_wrist_threshold(det) -> float:
    """Halfway between the highest held-out nominal score and a covered lens's score."""
    held_out = det.score(reach_frames("wrist", 40)[30:]).max()
    covered = det.score(np.zeros((1, 16, 16, 3), np.uint8))[0]
    assert covered > held_out
    return float((held_out + covered) / 2)


def test_eval_loads_a_real_anomaly_detector_from_detector_path(monkeypatch, tmp_path):
    """The saved AnomalyDetector artifact via --detector.path."""
    det = reach_detector("wrist", reach_frames("wrist", 30))
    det.threshold = covered_wrist_threshold(det)
    det.save_pretrained(tmp_path / "det")

    info, _ = run_cli(monkeypatch, tmp_path, "--safety=true", "--anomalies=occluder",
                      f"--detector.path={tmp_path / 'det'}")
    assert info["safety"]["stage_attempts"]["ER1"] == 2 and info["overall"]["pc_success"] == 100.0
    assert info["safety"]["false_alarm_frames"]["k"] == 0


def test_a_detector_process_whose_worker_died_holds_the_arm_still(tmp_path):
    """safety-eval scores in a worker process by default: losing the worker is a detector failure."""
    from reach_kit import LAYOUT, ReachEnv, lerobot_obs, make_policy, make_processors

    from safety_layer.detector.worker import DetectorProcess
    from safety_layer.layer import SafetyLayer
    from safety_layer.layer_config import SafetyLayerConfig
    from safety_layer.recovery.ladder import RecoveryConfig

    det = reach_detector("wrist", reach_frames("wrist", 30))
    det.threshold = covered_wrist_threshold(det)  # a loadable artifact has a finite threshold
    det.save_pretrained(tmp_path / "det")
    with DetectorProcess(tmp_path / "det") as detector:
        config = SafetyLayerConfig(layout=LAYOUT, frame_shape=[16, 16, 3], recovery=RecoveryConfig(max_resets=0))
        layer = SafetyLayer.build(make_policy(), *make_processors(), config, detector)
        obs = lerobot_obs(ReachEnv().reset(seed=0)[0])
        layer.reset()
        layer.select_action(obs)
        assert layer.records[-1].fail_safe is None and layer.records[-1].policy_action is not None
        detector._process.kill()
        action = layer.select_action(obs)
        assert "detector raised DetectorProcessError: the detector process" in layer.records[-1].fail_safe_detail
        assert action.tolist() == [[0.0, 0.0, 0.0, 0.0]]
        layer.close()


def test_eval_loads_a_multi_camera_detector_and_logs_each_cameras_score(monkeypatch, tmp_path):
    from safety_layer.detector import MultiCameraDetector

    wrist = reach_detector("wrist", reach_frames("wrist", 30))
    # The reach scene camera shows a constant image: sensor noise gives its bank a spread to z-score by.
    rng = np.random.default_rng(0)
    noisy = np.clip(reach_frames("scene", 30).astype(int) + rng.integers(-3, 4, (30, 16, 16, 3)), 0, 255)
    scene = reach_detector("scene", noisy[:20].astype(np.uint8))
    units = {wrist.camera_key: covered_wrist_threshold(wrist),
             scene.camera_key: 2.0 * float(scene.score(noisy[20:].astype(np.uint8)).max())}
    MultiCameraDetector({d.camera_key: d for d in (wrist, scene)}, units, threshold=1.0, debounce_n=2,
                        debounce_m=2).save_pretrained(tmp_path / "det")

    info, out = run_cli(monkeypatch, tmp_path, "--safety=true", "--anomalies=occluder",
                        f"--detector.path={tmp_path / 'det'}")
    assert info["safety"]["stage_attempts"]["ER1"] == 2 and info["overall"]["pc_success"] == 100.0
    assert info["safety"]["false_alarm_frames"]["k"] == 0
    assert [e["first_alarm_cameras"] for e in info["per_episode"]] == [["observation.images.wrist"]] * 2
    rows = rrd_entities(sorted(out.glob("**/*.rrd"))[0])
    assert rows["/safety/camera_score/wrist"] == rows["/safety/camera_score/scene"] == rows["/safety/score"] > 0


def test_policy_path_that_holds_no_saved_policy_fails_with_the_fix(tmp_path):
    saved = tmp_path / "run" / "checkpoints" / "last" / "pretrained_model"
    saved.mkdir(parents=True)
    (saved / "config.json").write_text("{}")
    check_policy_path([f"--policy.path={saved}"])
    check_policy_path(["--policy.path=lerobot/act_aloha"])  # a Hub id: lerobot resolves it
    check_policy_path(["--env.type=bowl"])
    with pytest.raises(SystemExit, match="checkpoints/last/pretrained_model"):
        check_policy_path([f"--policy.path={tmp_path / 'run'}"])
    with pytest.raises(SystemExit, match="no such directory"):
        check_policy_path([f"--policy.path={tmp_path / 'missing'}"])
    with pytest.raises(SystemExit, match="no such directory"):
        check_policy_path(["--policy.path=./missing/run"])


@pytest.mark.parametrize("process", [True, False])
def test_a_bad_detector_artifact_fails_before_the_env_and_policy_are_built(monkeypatch, tmp_path, process):
    """A NaN threshold in config.json is refused naming the file and field, and nothing is built first."""
    from safety_layer.detector.artifact import ArtifactError
    from safety_layer.evaluation import runner

    det = reach_detector("wrist", reach_frames("wrist", 4))
    det.threshold = 1.0
    det.save_pretrained(tmp_path / "det")
    config = tmp_path / "det" / "config.json"
    config.write_text(config.read_text().replace('"threshold": 1.0', '"threshold": NaN'))
    built = []
    monkeypatch.setattr(runner, "make_env", lambda *a, **k: built.append("env"))
    monkeypatch.setattr(runner, "make_policy", lambda *a, **k: built.append("policy"))
    with pytest.raises(ArtifactError, match=r"config\.json.*threshold"):
        run_cli(monkeypatch, tmp_path, "--safety=true", f"--detector.path={tmp_path / 'det'}",
                f"--detector.process={str(process).lower()}")
    assert built == []
