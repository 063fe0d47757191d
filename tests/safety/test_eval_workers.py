"""`safety-eval --workers=N`: episodes on spawned worker processes give the same results as in one."""

import json
from pathlib import Path

import pytest
from brightness_scorer import BrightnessScorer
from test_eval import covered_wrist_threshold, reach_detector, reach_frames, rrd_entities, run_cli


def comparable(out: Path) -> str:
    """What of OUT/eval_info.json must not depend on the worker count: all but wall times and the output
    directory (as JSON text, where NaN rates compare equal)."""
    info = json.loads((out / "eval_info.json").read_text())

    def episode(e):
        kept = {k: v for k, v in e.items() if not k.endswith("_s") and k != "rrd_path"}
        return {**kept, "rrd": Path(e["rrd_path"]).name}

    return json.dumps({"per_episode": [episode(e) for e in info["per_episode"]],
                       "overall": {k: info["overall"][k] for k in ("pc_success", "pc_success_ci95", "n_episodes",
                                                                   "avg_sum_reward", "avg_max_reward")},
                       "safety": {k: v for k, v in info["safety"].items() if k != "overhead"}}, sort_keys=True)


def run_both(monkeypatch, tmp_path, workers: int, *extra, **kwargs):
    one, one_out = run_cli(monkeypatch, tmp_path / "one", *extra, "--workers=1", **kwargs)
    many, many_out = run_cli(monkeypatch, tmp_path / "many", *extra, f"--workers={workers}", **kwargs)
    assert one["overall"]["workers"] == 1
    assert comparable(many_out) == comparable(one_out)
    assert (many_out / "tables.md").read_text() == (one_out / "tables.md").read_text()
    assert sorted(p.name for p in (many_out / "rerun").glob("*.rrd")) == \
        [f"episode_{i:03d}.rrd" for i in range(len(one["per_episode"]))]
    # A worker's recording holds what this process's would (the blueprint's views have random ids).
    rows = [{k: v for k, v in rrd_entities(out / "rerun" / "episode_001.rrd").items()
             if not k.startswith(("/view/", "/container/"))} for out in (one_out, many_out)]
    assert rows[0] == rows[1] and rows[0]["/events"] == one["per_episode"][1]["steps"]
    return one, many


def test_two_workers_replay_a_stochastic_policys_episodes_without_the_layer(monkeypatch, tmp_path):
    one, many = run_both(monkeypatch, tmp_path, 2, "--safety=false", "--videos=true", "--max_videos=2",
                         n_episodes=3, noise_std=0.02)
    assert many["overall"]["workers"] == 2
    assert [e["episode_ix"] for e in many["per_episode"]] == [0, 1, 2]  # merged back in episode order
    # Videos of the first max_videos episodes, whichever worker ran them.
    assert [Path(p).name for p in many["overall"]["video_paths"]] == ["eval_episode_0.mp4", "eval_episode_1.mp4"]
    assert all(Path(p).is_file() for p in many["overall"]["video_paths"])


def test_workers_with_the_layer_sum_the_ladders_counters_and_more_workers_than_episodes_are_clamped(
        monkeypatch, tmp_path):
    det = reach_detector("wrist", reach_frames("wrist", 30))
    det.threshold = covered_wrist_threshold(det)
    det.save_pretrained(tmp_path / "det")
    one, many = run_both(monkeypatch, tmp_path, 4, "--safety=true", "--anomalies=occluder",
                         f"--detector.path={tmp_path / 'det'}", "--detector.process=false", n_episodes=2)
    assert many["overall"]["workers"] == 2
    # Each worker's ladder counted one episode's attempt and clear: the run's counts are their sum.
    assert many["safety"]["stage_attempts"]["ER1"] == many["safety"]["stage_cleared"]["ER1"] == 2
    assert [e["stages_run"] for e in many["per_episode"]] == [["ER1"], ["ER1"]]


def test_a_detector_object_needs_one_worker_and_bad_worker_counts_are_refused(monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="--workers=2 with a detector object.*--detector.path"):
        run_cli(monkeypatch, tmp_path / "a", "--safety=true", "--workers=2", detector=BrightnessScorer(threshold=0.9))
    with pytest.raises(ValueError, match="--workers=0: must be >= 1"):
        run_cli(monkeypatch, tmp_path / "b", "--workers=0")
    with pytest.raises(ValueError, match="--workers=2 needs --paired_episodes=true"):
        run_cli(monkeypatch, tmp_path / "c", "--workers=2", "--paired_episodes=false")


def test_a_worker_that_fails_fails_the_run_with_its_traceback(monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="--safety=true needs --detector.path") as error:
        run_cli(monkeypatch, tmp_path, "--safety=true", "--workers=2")
    assert "load_safety_artifacts" in str(error.value.__cause__)  # the worker's traceback
