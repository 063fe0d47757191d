import json
import sys
from dataclasses import replace

import draccus
import numpy as np
import pytest
import torch
from synth_data import features

from safety_layer import AnomalyDetector, MultiCameraDetector, load_detector
from safety_layer.cli.train_detector import run
from safety_layer.detector import train as train_module
from safety_layer.detector.data import load_frames, lossy_video_note
from safety_layer.detector.detector import AnomalyDetector as FrameMember
from safety_layer.detector.motion import MotionDetector, lagged_states
from safety_layer.detector.sharpness import SharpnessDetector
from safety_layer.detector.threshold import conformal_threshold
from safety_layer.detector.train import train_detector, train_multi_camera
from safety_layer.detector.train_config import DatasetSpec, TrainDetectorConfig, check_ranges

CAM = "observation.images.wrist"


def test_load_frames_decodes_episodes_with_labels(synth_video_datasets):
    _, val = synth_video_datasets
    fs = load_frames("local/val", val, CAM, progress=False)
    assert fs.frames.dtype == np.uint8 and fs.frames.shape == (64, 128, 128, 3)
    assert fs.episodes.tolist() == [0, 1, 2, 3]
    assert fs.type_names == ["camera_covered", "bowl_covered"]
    # Episodes 1 and 3 are anomalous from an onset on; the labels and types line up with that.
    assert not fs.anomaly[fs.episode_index == 0].any() and fs.anomaly[fs.episode_index == 1].any()
    assert set(fs.anomaly_type[fs.anomaly].tolist()) == {1, 2} and (fs.anomaly_type[~fs.anomaly] == 0).all()
    assert fs.type_name(2) == "bowl_covered" and fs.type_name(7) == "type_6"
    # The occluder is visible in the decoded frames: anomalous frames differ from their episode's first frame.
    ep1 = fs.episode_index == 1
    first, occluded = fs.frames[ep1][0].astype(float), fs.frames[ep1][fs.anomaly[ep1]][0].astype(float)
    assert np.abs(occluded - first).mean() > 5
    only_ep2 = load_frames("local/val", val, CAM, episodes=[2], progress=False)
    assert len(only_ep2) == 16 and (only_ep2.episode_index == 2).all()


def test_frames_from_lossy_video_warn_that_live_frames_will_score_higher(synth_video_datasets, caplog):
    nominal, _ = synth_video_datasets  # written with LeRobot's default (lossy) encoder
    with caplog.at_level("WARNING"):
        load_frames("local/nominal", nominal, CAM, progress=False)
    assert "scores raw ones at run time" in caplog.text
    lossless = {"dtype": "video", "info": {"video.pix_fmt": "yuv444p", "video.crf": 0}}
    assert lossy_video_note(lossless) is None
    assert "pix_fmt yuv420p" in lossy_video_note({"dtype": "video", "info": {"video.pix_fmt": "yuv420p", "video.crf": 0}})
    assert lossy_video_note({"dtype": "image"}) is None


def test_missing_camera_key_lists_what_exists(synth_video_datasets):
    nominal, _ = synth_video_datasets
    with pytest.raises(KeyError, match=r"observation.images.top.*observation.images.wrist"):
        load_frames("local/nominal", nominal, "observation.images.top", progress=False)
    with pytest.raises(ValueError, match="not a camera"):
        load_frames("local/nominal", nominal, "observation.state", progress=False)


def test_empty_dataset_fails_clearly(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset.create("local/empty", fps=10, features=features(False), root=tmp_path / "empty", use_videos=False)
    ds.finalize()
    with pytest.raises(ValueError, match="empty"):
        load_frames("local/empty", tmp_path / "empty", CAM, progress=False)


def test_training_without_a_nominal_dataset_fails_clearly():
    with pytest.raises(ValueError, match="--dataset.root"):
        train_detector(TrainDetectorConfig())


@pytest.mark.parametrize("flag", ["dataset", "val", "test", "rollouts"])
def test_a_missing_local_dataset_root_names_the_flag_and_the_path_and_looks_nothing_up(flag, synth_video_datasets,
                                                                                       tmp_path):
    nominal, _ = synth_video_datasets
    cfg = TrainDetectorConfig(dataset=DatasetSpec(repo_id="local/nominal", root=str(nominal)))
    missing = tmp_path / "not_recorded"
    setattr(cfg, flag, DatasetSpec(repo_id="local/not_recorded", root=str(missing)))
    with pytest.raises(FileNotFoundError, match=f"--{flag}.root={missing}: no such directory"):
        train_detector(cfg)
    setattr(cfg, flag, DatasetSpec(repo_id="local/not_recorded"))  # a repo id alone would be a Hub download
    with pytest.raises(ValueError, match=f"give --{flag}.root=DIR.*never downloaded"):
        train_detector(cfg)
    missing.mkdir()
    setattr(cfg, flag, DatasetSpec(root=str(missing)))
    with pytest.raises(FileNotFoundError, match=r"is not a LeRobotDataset \(no meta/info.json\)"):
        train_detector(cfg)
    with pytest.raises(ValueError, match="never downloaded"):
        load_frames("local/nominal", None, CAM, progress=False)


@pytest.mark.parametrize("arg, message", [
    ("--dino.epochs=0", "--dino.epochs=0: must be an integer >= 1"),
    ("--batch_size=-1", "--batch_size=-1: must be an integer >= 1"),
    ("--bank.k=0", "--bank.k=0: must be an integer >= 1"),
    ("--threshold.false_alarm_rate=1.5", "--threshold.false_alarm_rate=1.5: must be a fraction in (0, 1)"),
    ("--threshold.val_fit_fraction=0", "--threshold.val_fit_fraction=0.0: must be a fraction in (0, 1)"),
    ("--threshold.calibration_fraction=1", "--threshold.calibration_fraction=1.0: must be a fraction in [0, 1)"),
    ("--threshold.start_false_alarm_rate=nan", "--threshold.start_false_alarm_rate=nan"),
    ("--threshold.debounce_n=4", "--threshold.debounce_n=4 > --threshold.debounce_m=3"),
    ("--threshold.method=best", "--threshold.method='best': must be one of"),
    ("--motion.lag=0", "--motion.lag=0: must be an integer >= 1"),
    ("--dataset.episodes=[0,-2]", "--dataset.episodes[1]=-2: must be an integer >= 0"),
])
def test_counts_and_ranges_are_checked_before_any_dataset_is_read_naming_the_flag(arg, message, monkeypatch):
    from safety_layer.cli.train_detector import main

    preset = "--config_path=safety_layer/configs/detector/cpu-small.yaml"
    cfg = draccus.parse(TrainDetectorConfig, args=[preset, arg])
    monkeypatch.setattr(sys, "argv", ["safety-train-detector", preset, arg])
    with pytest.raises(SystemExit) as exited:  # the nominal dataset is not even given: the flag fails first
        main()
    assert message in str(exited.value) and str(exited.value).startswith("safety-train-detector: ")
    with pytest.raises(ValueError, match="must be|n must be <= m"):
        check_ranges(cfg)


def test_the_presets_are_in_range():
    for preset in ("cpu-small", "cpu-small-bowl", "paper"):
        check_ranges(draccus.parse(TrainDetectorConfig, config_path=f"safety_layer/configs/detector/{preset}.yaml",
                                   args=[]))


def test_presets_parse_with_draccus():
    cfg = draccus.parse(TrainDetectorConfig, config_path="safety_layer/configs/detector/cpu-small.yaml", args=["--dino.epochs=3"])
    assert cfg.backbone.arch == "resnet18" and cfg.backbone.init == "random" and cfg.dino.epochs == 3
    assert cfg.camera_rois == {"observation.images.scene": [0.5, 0.0, 1.0, 1.0]}
    assert cfg.sparse_scaling_cameras == ["observation.images.wrist"]
    assert cfg.combination == "rank_ratio" and cfg.threshold.calibration_fraction > 0
    bowl = draccus.parse(TrainDetectorConfig, config_path="safety_layer/configs/detector/cpu-small-bowl.yaml", args=[])
    assert bowl.camera_keys == ["observation.images.wrist", "observation.images.scene"]
    assert bowl.motion.state_key == "observation.state" and bowl.motion.state_indices == [0, 1, 2, 6]
    assert bowl.sharpness.camera_key == "observation.images.wrist"
    # Everything else is cpu-small's.
    assert replace(bowl, camera_keys=None, motion=cfg.motion, sharpness=cfg.sharpness) == replace(cfg, dino=bowl.dino)
    paper = draccus.parse(TrainDetectorConfig, config_path="safety_layer/configs/detector/paper.yaml", args=[])
    assert paper.backbone.arch == "resnet50" and paper.dino.output_dim == 65536
    assert paper.dino.warmup_teacher_temp != paper.dino.teacher_temp


def test_cli_pipeline_writes_a_loadable_artifact_and_report(synth_video_datasets, tmp_path):
    nominal, val = synth_video_datasets
    cfg = draccus.parse(TrainDetectorConfig, args=[
        "--dataset.repo_id=local/nominal", f"--dataset.root={nominal}", "--val.repo_id=local/val",
        f"--val.root={val}", f"--output_dir={tmp_path / 'det'}", "--backbone.image_size=32", "--dino.epochs=1",
        "--dino.batch_size=8", "--dino.max_frames=16", "--dino.n_local_views=0", "--dino.output_dim=256", "--threshold.false_alarm_rate=0.25",
        "--progress=false",
    ])
    out = run(cfg)
    for name in ("backbone.safetensors", "bank.safetensors", "config.json", "report.md", "report.json",
                 "pr_curve.png", "score_histogram.png"):
        assert (out / name).is_file(), name
    config = json.loads((out / "config.json").read_text())
    assert config["threshold_info"]["method"] == "max_f1" and config["debounce"] == {"n": 2, "m": 3}
    assert {"conformal", "max_f1"} <= set(config["threshold_info"]["candidates"])
    report = json.loads((out / "report.json").read_text())
    assert "without_finetuning" in report and report["dino"]["steps"] == 2
    assert set(report["metrics"]["test_by_type"]) >= {"none"}
    det = AnomalyDetector.from_pretrained(out, camera_key=CAM, frame_hw=(128, 128))
    frames = load_frames("local/val", val, CAM, progress=False).frames[:4]
    scores = det.score(frames)
    assert scores.shape == (4,) and np.isfinite(scores).all()
    assert det.threshold == config["threshold"]


def test_cli_with_a_separate_test_set_and_no_finetuning(synth_video_datasets, tmp_path):
    nominal, val = synth_video_datasets
    cfg = draccus.parse(TrainDetectorConfig, args=[
        f"--dataset.root={nominal}", f"--val.root={val}", f"--test.root={val}", "--test.episodes=[2,3]",
        f"--output_dir={tmp_path / 'det'}", "--backbone.image_size=32", "--dino.enabled=false",
        "--threshold.method=conformal", "--threshold.false_alarm_rate=0.25", "--progress=false",
    ])
    report = json.loads((run(cfg) / "report.json").read_text())
    assert report["test_source"].startswith("labelled test dataset")
    assert report["splits"]["val_test_episodes"] == [2, 3] and report["splits"]["val_fit_episodes"] == [0, 1, 2, 3]
    assert report["metrics"]["threshold"]["method"] == "conformal" and "dino" not in report
    assert report["metrics"]["test_frames"]["n_frames"] == 32


def test_rollouts_join_the_bank_and_calibrate_the_threshold(synth_video_datasets, tmp_path):
    nominal, val = synth_video_datasets
    cfg = draccus.parse(TrainDetectorConfig, args=[
        f"--dataset.root={nominal}", "--dataset.episodes=[0,1]", f"--rollouts.root={nominal}",
        "--rollouts.episodes=[2,3]", f"--val.root={val}", f"--output_dir={tmp_path / 'det'}",
        "--backbone.image_size=32", "--dino.enabled=false", "--threshold.method=conformal",
        "--threshold.calibration_fraction=0.5", "--threshold.false_alarm_rate=0.25", "--progress=false",
    ])
    report = json.loads((run(cfg) / "report.json").read_text())
    splits = report["splits"]
    assert splits["calibration_source"] == f"rollouts {nominal}"
    # Both dataset episodes and one rollout episode (renumbered after them) in the bank, one calibrating.
    assert len(splits["bank_episodes"]) == 3 and {0, 1} < set(splits["bank_episodes"])
    assert len(splits["calibration_episodes"]) == 1 and report["timings"]["bank_frames"] == 3 * 16
    assert report["metrics"]["calibration_frames"]["n_frames"] == 16
    # One calibration episode cannot certify the default 5 % start rate: no start level is stored.
    assert "start" not in report["metrics"]["candidates"] and load_detector(tmp_path / "det").start_threshold is None


def test_frameset_keeps_successful_episodes_and_concatenates_with_renumbered_episodes():
    from safety_layer.detector.data import FrameSet

    def frameset(episodes, success):
        n = len(episodes)
        return FrameSet(np.zeros((n, 2, 2, 3), np.uint8), np.asarray(episodes), np.arange(n), np.zeros(n, bool),
                        np.zeros(n, np.int64), ["a"], np.asarray(success))

    rollouts = frameset([0, 0, 1, 1, 2, 2], [False, True, False, False, False, True])
    assert rollouts.successful_episodes().tolist() == [0, 2]
    both = frameset([0, 0, 1], [False, True, True]).concat(rollouts.select_episodes([0, 2]))
    assert both.episode_index.tolist() == [0, 0, 1, 2, 2, 4, 4] and len(both.success) == 7
    with pytest.raises(ValueError, match="no per-frame 'next.success'"):
        FrameSet(rollouts.frames, rollouts.episode_index, rollouts.frame_index, None, None, []).successful_episodes()


def test_cli_trains_one_detector_per_camera_and_calibrates_their_combination(synth_video_datasets, tmp_path):
    nominal, val = synth_video_datasets
    wrist, scene = CAM, "observation.images.scene"
    cfg = draccus.parse(TrainDetectorConfig, args=[
        f"--dataset.root={nominal}", f"--val.root={val}", f"--output_dir={tmp_path / 'det'}",
        f"--camera_keys=[{wrist},{scene}]", f"--camera_rois={{{scene}: [0.5, 0, 1, 1]}}",
        f"--sparse_scaling_cameras=[{wrist}]", f"--motion.camera_key={wrist}", "--motion.lag=2",
        f"--sharpness.camera_key={wrist}", "--sharpness.false_alarm_rate=0.1",
        "--backbone.image_size=32", "--dino.epochs=1", "--dino.batch_size=8",
        "--dino.max_frames=16", "--dino.n_local_views=0", "--dino.output_dim=256",
        "--threshold.false_alarm_rate=0.25", "--threshold.start_false_alarm_rate=0.5", "--progress=false",
    ])
    out = run(cfg)
    det = load_detector(out)
    wrist_motion, wrist_sharpness = f"{wrist}_motion", f"{wrist}_sharpness"
    assert isinstance(det, MultiCameraDetector) and det.camera_keys == (wrist, scene)
    assert list(det.members) == [wrist, scene, wrist_motion, wrist_sharpness]
    assert isinstance(det.members[wrist_sharpness], SharpnessDetector)
    # The temporal member judges the wrist camera's changes with that camera's fine-tuned backbone.
    motion = det.members[wrist_motion]
    assert isinstance(motion, MotionDetector) and motion.lag == 2 and motion.roi is None
    for name, tensor in motion.backbone.state_dict().items():
        torch.testing.assert_close(tensor, det.members[wrist].backbone.state_dict()[name])
    for sub in ("wrist", "scene", "wrist_motion", "wrist_sharpness"):
        assert (out / sub / "report.md").is_file() and (out / sub / "config.json").is_file()
    # The scene camera judges its region of interest only, the wrist camera its whole frame.
    assert det.members[scene].roi == (0.5, 0.0, 1.0, 1.0) and det.members[wrist].roi is None
    # Only the named camera's frame member scales its scores by the bank's spacing, and keeps it on reload.
    assert [k for k, m in det.members.items() if isinstance(m, FrameMember) and m.bank.sparse_scaling] == [wrist]
    assert det.members[wrist].bank.spacing.shape == (len(det.members[wrist].bank),)
    assert "region of interest [0.5, 0.0, 1.0, 1.0]" in (out / "scene" / "report.md").read_text()
    report = json.loads((out / "report.json").read_text())
    members = {k: json.loads((out / sub / "report.json").read_text()) for k, sub in report["members"].items()}
    # Each camera's unit is its own conformal threshold; the combination is calibrated on the same frames.
    for key, member in members.items():
        assert det.normalizers[key] == pytest.approx(member["metrics"]["candidates"]["conformal"]["value"])
        assert member["splits"] == report["splits"]
    # The sharpness member's unit is its conformal quantile at its own false-alarm rate.
    assert members[wrist_sharpness]["metrics"]["candidates"]["conformal"]["params"]["false_alarm_rate"] == 0.1
    assert members[wrist]["metrics"]["candidates"]["conformal"]["params"]["false_alarm_rate"] == 0.25
    assert det.threshold == pytest.approx(report["metrics"]["threshold"]["value"])
    # The start level is a quantile of the combined score over the calibration episodes' first frames only.
    start = report["metrics"]["candidates"]["start"]
    assert det.start_threshold == pytest.approx(start["value"]) and start["method"] == "conformal_start"
    assert start["params"]["n_episodes"] == len(report["splits"]["calibration_episodes"])
    assert "start" not in report["metrics"]["test_by_candidate"] and "Start check" in (out / "report.md").read_text()
    assert report["metrics"]["test_frames"]["n_frames"] == members[wrist]["metrics"]["test_frames"]["n_frames"]
    assert "without_finetuning" in report and "fine-tuned" in (out / "report.md").read_text()
    views = {k: load_frames("local/val", val, k, progress=False).frames[:6] for k in det.camera_keys}
    det.reset()
    combined = det.score(views)
    motion.reset()
    expected = np.max([det.members[k].score(views[k]) / det.normalizers[k] for k in (wrist, scene)]
                      + [motion.score(views[wrist]) / det.normalizers[wrist_motion]]
                      + [det.members[wrist_sharpness].score(views[wrist]) / det.normalizers[wrist_sharpness]], axis=0)
    np.testing.assert_allclose(combined, expected, rtol=1e-6)
    with pytest.raises(ValueError, match="must be one of camera_keys"):
        train_multi_camera(replace(cfg, motion=replace(cfg.motion, camera_key="observation.images.front")))
    with pytest.raises(ValueError, match="sharpness.camera_key 'observation.images.front' must be one of"):
        train_multi_camera(replace(cfg, sharpness=replace(cfg.sharpness, camera_key="observation.images.front")))
    with pytest.raises(ValueError, match="needs >= 2 distinct cameras"):
        train_multi_camera(replace(cfg, camera_keys=[wrist, wrist]))
    with pytest.raises(KeyError, match="'observation.images.front', which is not a camera"):
        train_multi_camera(replace(cfg, camera_rois={"observation.images.front": [0.5, 0, 1, 1]}))
    with pytest.raises(KeyError, match="sparse_scaling_cameras names 'observation.images.front'"):
        train_multi_camera(replace(cfg, sparse_scaling_cameras=["observation.images.front"]))


def test_cameras_trained_side_by_side_give_the_members_trained_one_after_another(synth_video_datasets, tmp_path):
    nominal, val = synth_video_datasets
    scene = "observation.images.scene"
    # Each worker also trains the temporal or sharpness member of its camera.
    args = [f"--dataset.root={nominal}", f"--val.root={val}", f"--camera_keys=[{CAM},{scene}]",
            f"--motion.camera_key={scene}", "--motion.lag=2", f"--sharpness.camera_key={CAM}",
            "--sharpness.false_alarm_rate=0.1",
            "--backbone.image_size=32", "--dino.epochs=1", "--dino.batch_size=8", "--dino.max_frames=16",
            "--dino.n_local_views=0", "--dino.output_dim=256", "--threshold.false_alarm_rate=0.25",
            "--num_threads=1", "--progress=false"]
    detectors = {}
    for workers in (1, 2):
        cfg = draccus.parse(TrainDetectorConfig, args=[*args, f"--camera_workers={workers}",
                                                       f"--output_dir={tmp_path / str(workers)}"])
        detectors[workers] = load_detector(run(cfg))
    one, two = detectors[1], detectors[2]
    assert list(one.members) == list(two.members) == [CAM, scene, f"{scene}_motion", f"{CAM}_sharpness"]
    assert one.normalizers == two.normalizers and one.threshold == two.threshold
    np.testing.assert_array_equal(one.members[f"{CAM}_sharpness"].mean, two.members[f"{CAM}_sharpness"].mean)
    for key, member in one.members.items():
        if isinstance(member, SharpnessDetector):
            continue
        torch.testing.assert_close(member.bank.features, two.members[key].bank.features, rtol=0, atol=0)
        for name, tensor in member.backbone.state_dict().items():
            torch.testing.assert_close(tensor, two.members[key].backbone.state_dict()[name], rtol=0, atol=0)
    with pytest.raises(ValueError, match="camera_workers"):
        check_ranges(replace(cfg, camera_workers=0))


def _rank_ratio_by_hand(det, scores: dict) -> np.ndarray:
    """Each member's score / normalizer from 1 on, below it its -log10 p-value over that of the normalizer."""
    units = []
    for k in det.members:
        cal, unit, s = det.calibration_scores[k], det.normalizers[k], np.asarray(scores[k], dtype=np.float64)
        rank = np.log10(_p_by_hand(cal, s)) / np.log10(_p_by_hand(cal, np.array([unit])))
        units.append(np.where(s >= unit, s / unit, np.minimum(rank, np.nextafter(1.0, 0.0))))
    return np.max(units, axis=0)


def _p_by_hand(calibration: np.ndarray, scores: np.ndarray) -> np.ndarray:
    return (1 + (calibration[None, :] >= scores[:, None]).sum(1)) / (len(calibration) + 1)


def test_a_ranked_combination_ranks_each_member_among_its_calibration_scores(synth_video_datasets, tmp_path):
    combination, by_hand = "rank_ratio", _rank_ratio_by_hand
    nominal, val = synth_video_datasets
    scene = "observation.images.scene"
    args = [f"--dataset.root={nominal}", f"--val.root={val}", f"--output_dir={tmp_path / 'det'}",
            f"--camera_keys=[{CAM},{scene}]", "--backbone.image_size=32", "--dino.enabled=false",
            "--threshold.method=conformal", "--threshold.false_alarm_rate=0.25", "--progress=false",
            f"--combination={combination}"]
    out = run(draccus.parse(TrainDetectorConfig, args=args))
    det, report = load_detector(out), json.loads((out / "report.json").read_text())
    assert det.combination == combination and report["combination"] == combination
    assert f"`{combination}`" in (out / "report.md").read_text()
    # The stored calibration scores are each member's own scores of the held-out calibration frames.
    calibration = {k: load_frames("local/nominal", nominal, k, episodes=report["splits"]["calibration_episodes"],
                                  progress=False).frames for k in det.camera_keys}
    raw = {k: member.score(calibration[k]) for k, member in det.members.items()}
    for key in det.members:
        np.testing.assert_allclose(det.calibration_scores[key], np.sort(raw[key]), rtol=1e-6)
    views = {k: load_frames("local/val", val, k, progress=False).frames[:8] for k in det.camera_keys}
    np.testing.assert_allclose(det.score(views), by_hand(det, {k: m.score(views[k]) for k, m in det.members.items()}),
                               rtol=1e-5)
    # The threshold is the combined calibration scores' conformal quantile at the stated rate.
    assert det.threshold == pytest.approx(conformal_threshold(by_hand(det, raw), 0.25).value, rel=1e-6)
    with pytest.raises(ValueError, match="choose one of"):
        run(draccus.parse(TrainDetectorConfig, args=[*args[:-1], "--combination=mean"]))
    with pytest.raises(ValueError, match=f"--combination={combination} ranks .* keep --threshold.calibration_fraction above 0"):
        run(draccus.parse(TrainDetectorConfig, args=[*args, "--threshold.calibration_fraction=0"]))


def test_a_state_conditioned_temporal_member_is_trained_on_the_states_at_both_ends(synth_video_datasets, tmp_path):
    nominal, val = synth_video_datasets
    scene = "observation.images.scene"
    args = [f"--dataset.root={nominal}", f"--val.root={val}", f"--output_dir={tmp_path / 'det'}",
            f"--camera_keys=[{CAM},{scene}]", f"--motion.camera_key={scene}", "--motion.lag=2",
            "--motion.state_key=observation.state", "--motion.state_indices=[0,1,2,6]", "--motion.state_weight=3",
            "--backbone.image_size=32", "--dino.enabled=false", "--threshold.method=conformal",
            "--threshold.false_alarm_rate=0.25", "--progress=false"]
    out = run(draccus.parse(TrainDetectorConfig, args=args))
    det, report = load_detector(out), json.loads((out / "scene_motion" / "report.json").read_text())
    motion = det.members[f"{scene}_motion"]
    assert motion.state_key == "observation.state" and motion.state_indices == [0, 1, 2, 6]
    assert det.state_keys == ("observation.state",) and report["motion"]["state_weight"] == 3
    # The bank's last 8 dimensions are the 4 state values now and 2 frames earlier, z-scored and weighted.
    bank_eps = report["splits"]["bank_episodes"]
    frames = load_frames("local/nominal", nominal, scene, episodes=bank_eps, progress=False)
    states = lagged_states(frames.states, frames.episode_index, frames.frame_index, 2, [0, 1, 2, 6])
    np.testing.assert_allclose(motion.bank.features[:, -8:].numpy(),
                               3 * (states - states.mean(0)) / states.std(0, ddof=1), rtol=1e-3, atol=1e-4)
    # Scored through the views, with the state, as the safety layer calls it.
    views = {k: load_frames("local/val", val, k, progress=False) for k in det.camera_keys}
    first = views[scene].episode_index == views[scene].episode_index[0]
    state = load_frames("local/val", val, scene, progress=False).states[first]
    det.reset()
    combined = det.score({**{k: v.frames[first] for k, v in views.items()}, "observation.state": state})
    motion.reset()
    offline = motion.score(views[scene].frames[first], state) / det.normalizers[f"{scene}_motion"]
    assert combined.shape == (first.sum(),) and (combined >= offline - 1e-5).all()
    with pytest.raises(ValueError, match="needs --motion.state_indices"):
        run(draccus.parse(TrainDetectorConfig, args=[*args, "--motion.state_indices=[]"]))


def test_a_multi_camera_training_draws_its_splits_once_and_every_member_sees_the_same_episodes(
        synth_video_datasets, tmp_path, monkeypatch):
    nominal, val = synth_video_datasets
    scene = "observation.images.scene"
    drawn, split_datasets = [], train_module.split_datasets

    def counted(*args, **kwargs):
        drawn.append(split_datasets(*args, **kwargs))
        return drawn[-1]

    monkeypatch.setattr(train_module, "split_datasets", counted)
    trained = train_multi_camera(draccus.parse(TrainDetectorConfig, args=[
        f"--dataset.root={nominal}", "--dataset.episodes=[0,1]", f"--rollouts.root={nominal}",
        "--rollouts.episodes=[2,3]", f"--val.root={val}", f"--output_dir={tmp_path / 'det'}",
        f"--camera_keys=[{CAM},{scene}]", f"--motion.camera_key={scene}", "--motion.lag=2",
        f"--sharpness.camera_key={CAM}", "--sharpness.false_alarm_rate=0.25", "--backbone.image_size=32",
        "--dino.enabled=false", "--threshold.method=conformal", "--threshold.calibration_fraction=0.5",
        "--threshold.false_alarm_rate=0.25", "--progress=false"]))
    assert len(drawn) == 1
    splits = drawn[0]
    # The members' reports list the episodes of that one split: both dataset episodes and one rollout
    # episode (renumbered after them) in the bank, the other rollout calibrating, val cut in two.
    assert list(trained.member_reports) == [CAM, scene, f"{scene}_motion", f"{CAM}_sharpness"]
    expected = trained.report.splits
    assert expected["bank_episodes"] == [0, 1, 2 + int(splits.rollout_bank[0])]
    assert expected["calibration_episodes"] == splits.calibration.tolist()
    assert expected["val_fit_episodes"] == splits.val_fit.tolist()
    assert expected["val_test_episodes"] == splits.val_test.tolist()
    for report in trained.member_reports.values():
        assert report.splits == expected
    # Every member was calibrated on the same calibration frames.
    n_calibration = {name: r.metrics["calibration_frames"]["n_frames"] for name, r in trained.member_reports.items()}
    assert set(n_calibration.values()) == {16}
