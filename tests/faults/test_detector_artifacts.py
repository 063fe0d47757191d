"""One test per fault of a detector artifact on disk: the load fails with an error that names the file, the
field and the fix (never a detector that loads and then never alarms), and the artifact is left as it was.
Through `load_detector` and, for the NaN threshold, through `DetectorProcess`, which reports the same error."""

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file as load_numpy
from safetensors.numpy import save_file as save_numpy
from safetensors.torch import load_file, save_file

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "detector"))

from detector_kit import make_detector  # noqa: E402

from safety_layer.detector import MultiCameraDetector, load_detector  # noqa: E402
from safety_layer.detector.artifact import ArtifactError  # noqa: E402
from safety_layer.detector.sharpness import SharpnessDetector  # noqa: E402
from safety_layer.detector.worker import DetectorProcess  # noqa: E402

torch.set_num_threads(1)
WRIST = "observation.images.wrist"
SHARP = WRIST + "_sharpness"
LOAD_TIMEOUT_S = 600.0  # a worker's imports took over 60 s on a loaded 2-core machine


def _frames(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = rng.integers(60, 200, (1, 32, 32, 3))
    return np.clip(base + rng.integers(-20, 21, (n, 32, 32, 3)), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory):
    """A saved frame detector ("single") and a rank-ratio ensemble of a frame and a sharpness member ("multi")."""
    root = tmp_path_factory.mktemp("artifacts")
    frames = _frames(12, 0)
    frame = make_detector(frames, image_size=32, feature_layer="layer1", camera_key=WRIST,
                          threshold_info={"candidates": {"conformal": {"value": 1.0}, "start": {"value": 0.8}}})
    frame.save_pretrained(root / "single")
    sharp = SharpnessDetector.fit(frames, camera_key=WRIST, frame_hw=(32, 32), threshold=3.0)
    calibration = {name: np.linspace(0.0, 2.0, 50) for name in (WRIST, SHARP)}
    MultiCameraDetector({WRIST: frame, SHARP: sharp}, {WRIST: 1.0, SHARP: 1.0}, threshold=1.0,
                        threshold_info={"candidates": {"conformal": {"value": 1.0}, "start": {"value": 0.9}}},
                        combination="rank_ratio", calibration_scores=calibration).save_pretrained(root / "multi")
    return root


@pytest.fixture
def single(artifacts, tmp_path) -> Path:
    return Path(shutil.copytree(artifacts / "single", tmp_path / "single"))


@pytest.fixture
def multi(artifacts, tmp_path) -> Path:
    return Path(shutil.copytree(artifacts / "multi", tmp_path / "multi"))


def _edit_json(path: Path, edit) -> None:
    config = json.loads(path.read_text())
    edit(config)
    path.write_text(json.dumps(config))  # NaN and inf are written as NaN and Infinity, as Python's json reads them


def _edit_tensors(path: Path, edit, numpy: bool = False) -> None:
    tensors = load_numpy(str(path)) if numpy else load_file(str(path))
    edit(tensors)
    (save_numpy if numpy else save_file)(tensors, str(path))


def _snapshot(directory: Path) -> dict:
    return {p: p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


def assert_rejected(directory: Path, error: type[Exception], *fragments: str) -> str:
    """Loading `directory` raises `error` whose message holds every fragment; no file of it changed."""
    before = _snapshot(directory)
    with pytest.raises(error) as raised:
        load_detector(directory)
    message = str(raised.value)
    for fragment in fragments:
        assert fragment in message, message
    assert _snapshot(directory) == before
    return message


def test_the_valid_artifacts_load(artifacts):
    assert load_detector(artifacts / "single").threshold == 1.0
    det = load_detector(artifacts / "multi")
    assert det.threshold == 1.0 and det.start_threshold == 0.9


def test_a_nan_threshold_fails_the_load(single):
    _edit_json(single / "config.json", lambda c: c.update(threshold=float("nan")))
    message = assert_rejected(single, ArtifactError, str(single / "config.json"), "'threshold'", "is nan")
    assert "safety-train-detector" in message  # the fix


def test_an_infinite_threshold_fails_the_load(single):
    _edit_json(single / "config.json", lambda c: c.update(threshold=float("inf")))
    assert_rejected(single, ArtifactError, str(single / "config.json"), "'threshold'", "never (inf)")


def test_a_negative_distance_threshold_fails_the_load(single):
    _edit_json(single / "config.json", lambda c: c.update(threshold=-0.5))
    assert_rejected(single, ArtifactError, str(single / "config.json"), "'threshold'", "must be > 0")


def test_a_stored_operating_point_that_is_not_a_number_fails_the_load(single):
    _edit_json(single / "config.json", lambda c: c["threshold_info"]["candidates"]["conformal"].update(value="high"))
    assert_rejected(single, ArtifactError, "'threshold_info.candidates.conformal.value'", "not a number")


def test_a_nan_start_level_fails_the_load(multi):
    _edit_json(multi / "multi_camera.json",
               lambda c: c["threshold_info"]["candidates"]["start"].update(value=float("nan")))
    assert_rejected(multi, ArtifactError, str(multi / "multi_camera.json"), "'threshold_info.candidates.start.value'")


def test_an_infinite_combined_threshold_fails_the_load(multi):
    _edit_json(multi / "multi_camera.json", lambda c: c.update(threshold=float("inf")))
    assert_rejected(multi, ArtifactError, str(multi / "multi_camera.json"), "'threshold'")


def test_a_nan_normalizer_fails_the_load(multi):
    _edit_json(multi / "multi_camera.json", lambda c: c["normalizers"].update({SHARP: float("nan")}))
    assert_rejected(multi, ArtifactError, str(multi / "multi_camera.json"), f"'normalizers.{SHARP}'", "is nan")


def test_a_zero_normalizer_fails_the_load(multi):
    _edit_json(multi / "multi_camera.json", lambda c: c["normalizers"].update({WRIST: 0.0}))
    assert_rejected(multi, ArtifactError, f"'normalizers.{WRIST}'", "must be > 0")


def test_a_normalizer_missing_for_a_member_fails_the_load(multi):
    _edit_json(multi / "multi_camera.json", lambda c: c["normalizers"].pop(SHARP))
    assert_rejected(multi, ArtifactError, "'normalizers'", "the members are")


def test_a_nan_bank_feature_fails_the_load(single):
    _edit_tensors(single / "bank.safetensors", lambda t: t["features"].__setitem__((3, 5), float("nan")))
    assert_rejected(single, ArtifactError, str(single / "bank.safetensors"), "'features'", "NaN or inf",
                    "index (3, 5)")


def test_an_infinite_bank_std_fails_the_load(single):
    _edit_tensors(single / "bank.safetensors", lambda t: t["std"].__setitem__(0, float("inf")))
    assert_rejected(single, ArtifactError, str(single / "bank.safetensors"), "'std'", "NaN or inf")


def test_a_bank_of_the_wrong_feature_dimension_fails_the_load(single):
    def widen(tensors):
        for name in ("features", "mean", "std"):
            tensors[name] = torch.cat([tensors[name], tensors[name][..., :1]], dim=-1)
    _edit_tensors(single / "bank.safetensors", widen)
    assert_rejected(single, ArtifactError, str(single / "bank.safetensors"), "'features'", "65-d features",
                    "says 64", "different detectors")


def test_a_config_feature_dim_the_backbone_does_not_give_fails_the_load(single):
    _edit_json(single / "config.json", lambda c: c.update(feature_layer="layer2"))  # 128-d, the bank holds 64
    assert_rejected(single, ArtifactError, str(single / "config.json"), "'feature_dim'", "layer2's 128")


def test_a_nan_backbone_weight_fails_the_load(single):
    _edit_tensors(single / "backbone.safetensors", lambda t: t["body.0.weight"].__setitem__(0, float("nan")))
    assert_rejected(single, ArtifactError, str(single / "backbone.safetensors"), "'body.0.weight'", "NaN or inf")


def test_a_nan_sharpness_statistic_fails_the_load(multi):
    _edit_tensors(multi / "wrist_sharpness" / "statistics.safetensors",
                  lambda t: t["mean"].__setitem__(2, np.nan), numpy=True)
    assert_rejected(multi, ArtifactError, str(multi / "wrist_sharpness" / "statistics.safetensors"), "'mean'")


def test_a_nan_calibration_score_fails_the_load(multi):
    _edit_tensors(multi / "calibration_scores.safetensors", lambda t: t[WRIST].__setitem__(7, np.nan), numpy=True)
    assert_rejected(multi, ArtifactError, str(multi / "calibration_scores.safetensors"), f"'{WRIST}'", "NaN or inf")


def test_a_member_path_out_of_the_artifact_fails_the_load(multi, tmp_path):
    shutil.copytree(multi / "wrist", tmp_path / "x")  # a detector there, which must not be read
    _edit_json(multi / "multi_camera.json", lambda c: c["members"].update({WRIST: "../x"}))
    assert_rejected(multi, ArtifactError, str(multi / "multi_camera.json"), f"'members.{WRIST}'", "'../x'",
                    "outside the detector directory")


def test_an_absolute_member_path_fails_the_load(multi, tmp_path):
    shutil.copytree(multi / "wrist", tmp_path / "elsewhere")
    _edit_json(multi / "multi_camera.json", lambda c: c["members"].update({WRIST: str(tmp_path / "elsewhere")}))
    assert_rejected(multi, ArtifactError, f"'members.{WRIST}'", "outside the detector directory")


def test_a_member_directory_linked_out_of_the_artifact_fails_the_load(multi, tmp_path):
    shutil.copytree(multi / "wrist", tmp_path / "linked")
    (multi / "link").symlink_to(tmp_path / "linked", target_is_directory=True)
    _edit_json(multi / "multi_camera.json", lambda c: c["members"].update({WRIST: "link"}))
    assert_rejected(multi, ArtifactError, f"'members.{WRIST}'", "resolves to")


def test_a_truncated_config_fails_the_load_naming_the_file_and_the_fix(single):
    text = (single / "config.json").read_text()
    (single / "config.json").write_text(text[: len(text) // 2])
    assert_rejected(single, ArtifactError, str(single / "config.json"), "not valid JSON", "truncated",
                    "safety-train-detector", "restore the file")


def test_a_truncated_member_config_fails_the_load(multi):
    (multi / "wrist_sharpness" / "config.json").write_text('{"format_version": 1, "kind": "sharp')
    assert_rejected(multi, ArtifactError, str(multi / "wrist_sharpness" / "config.json"), "not valid JSON")


def test_a_config_that_is_not_an_object_fails_the_load(single):
    (single / "config.json").write_text("[1, 2]")
    assert_rejected(single, ArtifactError, str(single / "config.json"), "JSON list")


def test_a_missing_backbone_file_fails_the_load(single):
    (single / "backbone.safetensors").unlink()
    assert_rejected(single, FileNotFoundError, str(single / "backbone.safetensors"), "is missing",
                    "copy the whole detector directory")


def test_a_truncated_bank_file_fails_the_load(single):
    data = (single / "bank.safetensors").read_bytes()
    (single / "bank.safetensors").write_bytes(data[: len(data) // 3])
    assert_rejected(single, ArtifactError, str(single / "bank.safetensors"), "cannot be read as safetensors")


def test_an_unknown_format_version_fails_the_load(single):
    _edit_json(single / "config.json", lambda c: c.update(format_version=2))
    assert_rejected(single, ArtifactError, str(single / "config.json"), "'format_version'", "is 2")


def test_an_unknown_member_kind_fails_the_load(multi):
    _edit_json(multi / "wrist" / "config.json", lambda c: c.update(kind="hologram"))
    assert_rejected(multi, ValueError, str(multi / "wrist" / "config.json"), "'hologram'", "known kinds")


def test_a_debounce_window_no_alarm_can_fill_fails_the_load(single):
    _edit_json(single / "config.json", lambda c: c.update(debounce={"n": 4, "m": 3}))
    assert_rejected(single, ArtifactError, str(single / "config.json"), "'debounce'", "n must be <= m")


def test_a_missing_required_field_fails_the_load(single):
    _edit_json(single / "config.json", lambda c: c.pop("camera_key"))
    assert_rejected(single, ArtifactError, str(single / "config.json"), "'camera_key'", "is missing")


def test_the_detector_process_reports_the_loaders_error_naming_the_file(single):
    _edit_json(single / "config.json", lambda c: c.update(threshold=float("nan")))
    with (DetectorProcess(single, timeout_s=LOAD_TIMEOUT_S) as process,
          pytest.raises(ArtifactError, match=r"config\.json, field 'threshold': is nan")):
        process.make_debouncer()  # the caller gets the loader's own error type, naming the file
