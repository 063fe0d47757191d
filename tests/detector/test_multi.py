"""MultiCameraDetector: per-camera units, any camera's anomaly counts, save/load, clear errors."""

import json

import numpy as np
import pytest
from detector_kit import make_detector

from safety_layer import AnomalyDetector, MultiCameraDetector, load_detector

WRIST, SCENE = "observation.images.wrist", "observation.images.scene"


@pytest.fixture(scope="module")
def multi(synth_frames):
    bank, nominal, _ = synth_frames
    members = {key: make_detector(bank, camera_key=key) for key in (WRIST, SCENE)}
    # Units: just above each camera's highest held-out nominal score; the scene's is larger on purpose.
    normalizers = {key: 1.01 * float(det.score(nominal).max()) for key, det in members.items()}
    normalizers[SCENE] *= 3.0
    return MultiCameraDetector(members, normalizers, threshold=1.0, debounce_n=2, debounce_m=3)


def test_an_anomaly_seen_by_one_camera_only_is_flagged(multi, synth_frames):
    _, nominal, occluded = synth_frames
    wrist_sees_it = multi.score_views({WRIST: occluded, SCENE: nominal})
    scene_sees_it = {WRIST: nominal, SCENE: occluded}
    # Each camera's score is in units of its own normalizer.
    np.testing.assert_allclose(wrist_sees_it[WRIST], multi.members[WRIST].score(occluded) / multi.normalizers[WRIST],
                               rtol=1e-6)
    np.testing.assert_allclose(multi.score(scene_sees_it),
                               np.maximum(multi.members[WRIST].score(nominal) / multi.normalizers[WRIST],
                                          multi.members[SCENE].score(occluded) / multi.normalizers[SCENE]),
                               rtol=1e-6)
    assert multi.is_anomalous({WRIST: occluded, SCENE: nominal}).all()
    assert not multi.is_anomalous({WRIST: nominal, SCENE: nominal}).any()


def test_save_load_round_trip_and_load_detector_picks_the_kind(multi, synth_frames, tmp_path):
    _, nominal, occluded = synth_frames
    views = {WRIST: np.concatenate([nominal, occluded]), SCENE: np.concatenate([occluded, nominal])}
    multi.threshold_info = {"method": "conformal", "candidates": {"conformal": {"value": 1.0, "method": "conformal"},
                                                                  "max_f1": {"value": 0.7, "method": "max_f1"}}}
    multi.save_pretrained(tmp_path / "det")
    assert (tmp_path / "det" / "wrist" / "config.json").is_file() and (tmp_path / "det" / "scene" / "config.json").is_file()
    loaded = load_detector(tmp_path / "det")
    assert isinstance(loaded, MultiCameraDetector) and loaded.camera_keys == (WRIST, SCENE)
    np.testing.assert_array_equal(loaded.score(views), multi.score(views))
    assert loaded.normalizers == multi.normalizers and loaded.make_debouncer().m == 3
    loaded.use_threshold("max_f1")
    assert loaded.threshold == 0.7
    assert isinstance(load_detector(tmp_path / "det" / "wrist"), AnomalyDetector)
    with pytest.raises(ValueError, match="multi-camera detector: load it with"):
        AnomalyDetector.from_pretrained(tmp_path / "det")
    config = json.loads((tmp_path / "det" / "multi_camera.json").read_text())
    config["members"][SCENE] = "elsewhere"
    (tmp_path / "det" / "multi_camera.json").write_text(json.dumps(config))
    with pytest.raises(FileNotFoundError, match="holds no detector"):
        load_detector(tmp_path / "det")


def test_bad_combinations_fail_clearly(multi, synth_frames):
    bank, nominal, _ = synth_frames
    wrist = multi.members[WRIST]
    with pytest.raises(KeyError, match="no frames of camera"):
        multi.score_views({WRIST: nominal})
    with pytest.raises(ValueError, match="frame detector of camera 'observation.images.wrist'"):
        MultiCameraDetector({WRIST: wrist, SCENE: wrist}, {WRIST: 1.0, SCENE: 1.0})
    with pytest.raises(ValueError, match="finite and > 0"):
        MultiCameraDetector(multi.members, {WRIST: 1.0, SCENE: 0.0})
    with pytest.raises(ValueError, match=">= 2 members"):
        MultiCameraDetector({WRIST: wrist}, {WRIST: 1.0})
