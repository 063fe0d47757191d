import json

import numpy as np
import pytest
import torch
from detector_kit import make_detector

from safety_layer import AnomalyDetector
from safety_layer.detector.debounce import NofMDebounce
from safety_layer.detector.preprocess import chw_float_to_hwc_uint8


@pytest.fixture(scope="module")
def detector(synth_frames):
    bank, _, _ = synth_frames
    return make_detector(bank)


def test_occluded_frames_score_above_nominal_frames(detector, synth_frames):
    _, nominal, occluded = synth_frames
    s_nominal, s_occluded = detector.score(nominal), detector.score(occluded)
    assert s_nominal.dtype == np.float32 and s_nominal.shape == (len(nominal),)
    assert s_occluded.min() > s_nominal.max()


def test_save_load_round_trip_gives_identical_scores(detector, synth_frames, tmp_path):
    _, nominal, occluded = synth_frames
    frames = np.concatenate([nominal, occluded])
    detector.threshold = 12.5
    detector.save_pretrained(tmp_path / "det")
    loaded = AnomalyDetector.from_pretrained(tmp_path / "det")
    np.testing.assert_array_equal(loaded.score(frames), detector.score(frames))
    assert loaded.threshold == 12.5
    assert loaded.camera_key == "observation.images.wrist"
    assert (loaded.debounce_n, loaded.debounce_m) == (detector.debounce_n, detector.debounce_m)
    np.testing.assert_array_equal(loaded.is_anomalous(frames), loaded.score(frames) >= 12.5)
    config = json.loads((tmp_path / "det" / "config.json").read_text())
    assert config["feature_dim"] == 512 and config["frame_hw"] == [128, 128] and config["threshold"] == 12.5


def test_an_artifact_with_a_release_bank_from_before_its_removal_loads_and_ignores_it(detector, synth_frames,
                                                                                     tmp_path):
    _, nominal, _ = synth_frames
    directory = detector.save_pretrained(tmp_path / "det")
    config = json.loads((directory / "config.json").read_text())
    release = {"value": 3.0, "method": "conformal_release"}
    (directory / "config.json").write_text(json.dumps({**config, "release": release}))
    (directory / "release_bank.safetensors").write_bytes(b"a release bank of an older version")
    loaded = AnomalyDetector.from_pretrained(directory)
    np.testing.assert_array_equal(loaded.score(nominal), detector.score(nominal))
    assert "release" not in loaded.extra and "release" not in loaded.config_dict()
    loaded.save_pretrained(tmp_path / "again")
    assert "release" not in json.loads((tmp_path / "again" / "config.json").read_text())
    assert not (tmp_path / "again" / "release_bank.safetensors").exists()


def test_mid_level_feature_layer_is_the_pooled_stage_output_and_survives_save_load(synth_frames, tmp_path):
    bank, nominal, occluded = synth_frames
    det = make_detector(bank, feature_layer="layer2")
    x = torch.randn(2, 3, 64, 64)
    body = det.backbone.body
    stem, layer1, layer2 = body[:4], body[4], body[5]  # conv1, bn1, relu, maxpool, then the stages
    torch.testing.assert_close(det.backbone.features(x), layer2(layer1(stem(x))).mean(dim=(2, 3)))
    assert det.feature_dim == 128
    assert det.score(occluded).min() > det.score(nominal).max()

    det.save_pretrained(tmp_path / "det")
    loaded = AnomalyDetector.from_pretrained(tmp_path / "det")
    assert loaded.backbone.feature_layer == "layer2"
    np.testing.assert_array_equal(loaded.score(nominal), det.score(nominal))

    config = json.loads((tmp_path / "det" / "config.json").read_text())
    del config["feature_layer"]  # an artifact from before the option existed used the final stage
    (tmp_path / "det" / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="bank feature dim 128 does not match resnet18 layer4's 512"):
        AnomalyDetector.from_pretrained(tmp_path / "det")


def test_region_of_interest_ignores_pixels_outside_it_and_survives_save_load(synth_frames, tmp_path):
    bank, nominal, occluded = synth_frames  # the occluder covers rows 30-79 of the 128-px frames
    det = make_detector(bank, roi=(0.25, 0.0, 1.0, 1.0))
    assert det.score(occluded).min() > det.score(nominal).max()
    outside = nominal.copy()
    outside[:, :32] = 0  # the rows above the region
    np.testing.assert_array_equal(det.score(outside), det.score(nominal))
    whole = make_detector(bank)
    assert not np.array_equal(whole.score(outside), whole.score(nominal))

    det.save_pretrained(tmp_path / "det")
    loaded = AnomalyDetector.from_pretrained(tmp_path / "det")
    assert loaded.roi == (0.25, 0.0, 1.0, 1.0)
    np.testing.assert_array_equal(loaded.score(occluded), det.score(occluded))
    config = json.loads((tmp_path / "det" / "config.json").read_text())
    del config["roi"]  # an artifact from before the option existed looked at the whole frame
    (tmp_path / "det" / "config.json").write_text(json.dumps(config))
    assert AnomalyDetector.from_pretrained(tmp_path / "det").roi is None


@pytest.mark.parametrize("roi, message", [
    ((0.6, 0.0, 0.5, 1.0), "0 <= top < bottom <= 1"),
    ((0.0, -0.1, 1.0, 1.0), "0 <= left < right <= 1"),
    ((0.5, 0.0, 1.0), r"\[top, left, bottom, right\]"),
])
def test_malformed_regions_of_interest_fail_clearly(synth_frames, roi, message):
    with pytest.raises(ValueError, match=message):
        make_detector(synth_frames[0][:4], roi=roi)


def test_features_are_the_eager_trunks_bit_for_bit_from_a_trace_built_at_construction(synth_frames):
    from safety_layer.detector.preprocess import frames_to_tensor

    bank, nominal, _ = synth_frames
    det = make_detector(bank, roi=(0.25, 0.0, 1.0, 1.0))
    assert len(det._traced) == 1 and isinstance(next(iter(det._traced.values())), torch.jit.ScriptModule)
    for frames in (nominal[:1], nominal[:5]):
        with torch.inference_mode():
            eager = det.backbone.features(frames_to_tensor(frames, det.image_size, "cpu", det.roi))
        torch.testing.assert_close(det.features(frames), eager, rtol=0, atol=0)


def test_make_debouncer_uses_the_stored_window(synth_frames):
    det = make_detector(synth_frames[0][:8], debounce_n=2, debounce_m=3)
    debouncer = det.make_debouncer()
    assert isinstance(debouncer, NofMDebounce) and (debouncer.n, debouncer.m) == (2, 3)
    assert [debouncer.update(x) for x in (True, False, True, False, False)] == [False, False, True, False, False]


def test_mismatched_checkpoints_fail_clearly(detector, tmp_path):
    path = detector.save_pretrained(tmp_path / "det")
    with pytest.raises(ValueError, match="camera 'observation.images.wrist', not 'observation.images.scene'"):
        AnomalyDetector.from_pretrained(path, camera_key="observation.images.scene")
    with pytest.raises(ValueError, match=r"expects \(128, 128\) frames, not \(96, 96\)"):
        AnomalyDetector.from_pretrained(path, frame_hw=(96, 96))
    with pytest.raises(ValueError, match="feature dim 512, not 2048"):
        AnomalyDetector.from_pretrained(path, feature_dim=2048)
    config = json.loads((path / "config.json").read_text())
    config["feature_dim"] = 2048
    (path / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="different detectors"):
        AnomalyDetector.from_pretrained(path)
    with pytest.raises(FileNotFoundError, match="not a detector directory"):
        AnomalyDetector.from_pretrained(tmp_path / "nowhere")


def test_bad_frames_fail_with_clear_messages(detector, synth_frames):
    frames = synth_frames[1][:2]
    with pytest.raises(TypeError, match="uint8"):
        detector.score(frames.astype(np.float32) / 255)
    nan_frames = frames.astype(np.float32)
    nan_frames[0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        detector.score(nan_frames)
    with pytest.raises(ValueError, match=r"\(B, H, W, 3\)"):
        detector.score(frames[0])
    with pytest.raises(ValueError, match=r"\(B, H, W, 3\)"):
        detector.score(frames.transpose(0, 3, 1, 2))
    with pytest.raises(ValueError, match="trained on 128x128"):
        detector.score(frames[:, :96, :96])
    with pytest.raises(ValueError, match="empty"):
        detector.score(frames[:0])
    with pytest.raises(TypeError, match="torch.Tensor"):
        detector.score(torch.from_numpy(frames))


def test_dataset_float_images_convert_to_the_same_uint8_frames(synth_frames):
    frames = synth_frames[1][:3]
    chw_float = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0
    np.testing.assert_array_equal(chw_float_to_hwc_uint8(chw_float), frames)


def test_use_threshold_switches_to_a_stored_operating_point(synth_frames):
    det = make_detector(synth_frames[0][:8])
    det.threshold_info = {"method": "max_f1", "candidates": {"max_f1": {"value": 3.0, "method": "max_f1"},
                                                             "conformal": {"value": 9.0, "method": "conformal"}}}
    det.threshold = 3.0
    det.use_threshold("conformal")
    assert det.threshold == 9.0 and det.threshold_info["method"] == "conformal"
    with pytest.raises(ValueError, match=r"no 'quantile' threshold; it has \['conformal', 'max_f1'\]"):
        det.use_threshold("quantile")
    det.use_threshold("5.5")  # a score given on the command line
    assert det.threshold == 5.5 and det.threshold_info["method"] == "given"
    assert set(det.threshold_info["candidates"]) == {"conformal", "max_f1"}
    with pytest.raises(ValueError, match="finite score"):
        det.use_threshold("nan")
