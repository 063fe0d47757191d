"""MultiCameraDetector: per-member units (ratios, or ranks joined to ratios), any member's anomaly counts,
save/load, clear errors."""

import json

import numpy as np
import pytest
from detector_kit import make_detector

from safety_layer import AnomalyDetector, MultiCameraDetector, load_detector
from safety_layer.detector.multi import combined_score, conformal_p_values, member_units, rank_ratio_units
from safety_layer.detector.threshold import conformal_threshold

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


def test_conformal_p_values_rank_a_score_among_the_calibration_scores():
    calibration = np.array([4.0, 1.0, 3.0, 2.0])
    # (1 + #calibration >= s) / (n + 1): below all, tied with one, above all.
    np.testing.assert_allclose(conformal_p_values([0.5, 2.0, 9.0], calibration), [1.0, 0.8, 0.2])


def test_rank_ratio_ranks_the_nominal_bulk_and_keeps_every_decision_of_max_ratio_from_1_on():
    rng = np.random.default_rng(1)
    # A light-tailed member and a heavy-tailed one, each with its 1 % calibration quantile as its unit.
    light, heavy = rng.normal(1.0, 0.1, 4000), 5.0 * rng.standard_exponential(4000)
    calibration = {WRIST: light[:2000], SCENE: heavy[:2000]}
    normalizers = {k: conformal_threshold(v, 0.01).value for k, v in calibration.items()}
    fresh = {WRIST: light[2000:], SCENE: heavy[2000:]}
    ratio = member_units(fresh, "max_ratio", normalizers)
    ranked = member_units(fresh, "rank_ratio", normalizers, calibration)
    for name in fresh:
        above = ratio[name] >= 1.0
        np.testing.assert_array_equal(ranked[name][above], ratio[name][above])
        assert (ranked[name][~above] >= 0).all() and (ranked[name][~above] < 1).all()
        order = np.argsort(fresh[name])
        assert (np.diff(ranked[name][order]) >= 0).all()
    # Divided by one quantile, the light member's bulk sits near its unit and wins the maximum on nearly
    # every nominal frame; ranked, each member is the larger on about half of them.
    light_wins = {"max_ratio": np.mean(ratio[WRIST] > ratio[SCENE]), "rank_ratio": np.mean(ranked[WRIST] > ranked[SCENE])}
    assert light_wins["max_ratio"] > 0.95 and light_wins["rank_ratio"] == pytest.approx(0.5, abs=0.05)
    for level in (1.0, 1.1, 2.0):
        np.testing.assert_array_equal(combined_score(ranked) >= level, combined_score(ratio) >= level)


def test_rank_ratio_keeps_nan_and_refuses_a_unit_no_rank_reaches():
    calibration = np.arange(1.0, 101.0)
    units = rank_ratio_units([np.nan, 0.0, 50.0, 99.0, 200.0], 99.0, calibration)
    assert np.isnan(units[0]) and units[1] == 0.0 and 0.0 < units[2] < 1.0 and units[3] == 1.0 and units[4] == pytest.approx(200 / 99)
    # A score above every calibration one but below the unit still ranks below 1.
    assert rank_ratio_units([100.5], 101.0, calibration)[0] < 1.0
    with pytest.raises(ValueError, match="no rank reaches it"):
        rank_ratio_units([1.0], 0.5, calibration)
    assert np.isnan(member_units({WRIST: np.array([np.nan])}, "rank_ratio", {WRIST: 99.0}, {WRIST: calibration})[WRIST]).all()


def test_a_rank_ratio_detector_round_trips_and_needs_its_calibration_scores(multi, synth_frames, tmp_path):
    _, nominal, occluded = synth_frames
    calibration = {name: det.score(nominal) for name, det in multi.members.items()}
    det = MultiCameraDetector(multi.members, multi.normalizers, threshold=1.0, combination="rank_ratio",
                              calibration_scores=calibration)
    both = {WRIST: np.concatenate([nominal, occluded]), SCENE: np.concatenate([occluded, nominal])}
    # The occluded frames' decisions at the unit are max_ratio's (the fixture's detector).
    np.testing.assert_array_equal(det.is_anomalous(both), multi.is_anomalous(both))
    assert det.is_anomalous({WRIST: occluded, SCENE: nominal}).all()
    det.save_pretrained(tmp_path / "det")
    loaded = load_detector(tmp_path / "det")
    assert loaded.combination == "rank_ratio"
    np.testing.assert_array_equal(loaded.score(both), det.score(both))
    (tmp_path / "det" / "calibration_scores.safetensors").unlink()
    with pytest.raises(FileNotFoundError, match="combines its members by rank_ratio, which needs their calibration"):
        load_detector(tmp_path / "det")
    with pytest.raises(ValueError, match="combination rank_ratio needs every member's calibration scores"):
        MultiCameraDetector(multi.members, multi.normalizers, combination="rank_ratio")
    with pytest.raises(ValueError, match="no rank reaches it"):
        MultiCameraDetector(multi.members, {WRIST: 1e-9, SCENE: multi.normalizers[SCENE]}, combination="rank_ratio",
                            calibration_scores=calibration)


def test_calibration_scores_must_cover_every_member_and_be_finite_and_removed_combinations_fail_clearly(
        multi, synth_frames, tmp_path):
    _, nominal, _ = synth_frames
    calibration = {name: det.score(nominal) for name, det in multi.members.items()}
    with pytest.raises(ValueError, match="needs every member's calibration scores"):
        MultiCameraDetector(multi.members, multi.normalizers, combination="rank_ratio",
                            calibration_scores={WRIST: calibration[WRIST]})
    with pytest.raises(ValueError, match="empty or hold NaN"):
        MultiCameraDetector(multi.members, multi.normalizers, combination="rank_ratio",
                            calibration_scores={WRIST: calibration[WRIST], SCENE: np.array([np.nan])})
    for removed in ("mean", "min_p"):
        with pytest.raises(ValueError, match=f"unknown combination '{removed}'"):
            MultiCameraDetector(multi.members, multi.normalizers, combination=removed)
    # An artifact combined by the removed min_p rule says so when loaded, instead of scoring otherwise.
    multi.save_pretrained(tmp_path / "det")
    config = json.loads((tmp_path / "det" / "multi_camera.json").read_text())
    (tmp_path / "det" / "multi_camera.json").write_text(json.dumps({**config, "combination": "min_p"}))
    with pytest.raises(ValueError, match="combines its members by 'min_p', which this version does not have"):
        load_detector(tmp_path / "det")
