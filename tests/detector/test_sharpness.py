"""SharpnessDetector: blur lowers the detail energies across its direction, blurred frames outscore nominal
ones, it joins a multi-camera detector, round-trips, and fails clearly."""

import json

import numpy as np
import pytest
from detector_kit import make_detector

from safety_layer import MultiCameraDetector, load_detector
from safety_layer.detector.multi import sharpness_member_name
from safety_layer.detector.sharpness import DIRECTIONS, STATISTICS_FILE, SharpnessDetector, detail_energies

WRIST = "observation.images.wrist"


def blur(frames: np.ndarray, length: int = 9, axis: int = 2) -> np.ndarray:
    """A box blur of `length` pixels along image axis 1 (rows) or 2 (columns): a camera moving that way."""
    pad = [(0, 0)] * frames.ndim
    pad[axis] = (length // 2, length // 2)
    padded = np.pad(frames.astype(np.float64), pad, mode="edge")  # zero padding would add dark edges
    out = np.apply_along_axis(lambda line: np.convolve(line, np.ones(length) / length, mode="valid"), axis, padded)
    return out.round().clip(0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def sharpness(synth_frames):
    bank, _, _ = synth_frames
    return SharpnessDetector.fit(bank, camera_key=WRIST, frame_hw=bank.shape[1:3])


def test_blur_lowers_the_detail_across_its_direction_most(synth_frames):
    _, nominal, _ = synth_frames
    horizontal, vertical = DIRECTIONS.index("horizontal"), DIRECTIONS.index("vertical")
    for axis, across, along in ((2, horizontal, vertical), (1, vertical, horizontal)):
        drop = detail_energies(nominal) - detail_energies(blur(nominal, axis=axis))
        assert (drop[:, across] > drop[:, along] + 0.25).all() and (drop > 0).all()
    uniform = detail_energies(np.full((1, 32, 32, 3), 128, np.uint8))
    assert np.isfinite(uniform).all() and (uniform < detail_energies(nominal).min()).all()


def test_blurred_frames_outscore_every_nominal_frame_and_extra_detail_does_not(sharpness, synth_frames):
    _, nominal, _ = synth_frames
    nominal_scores = sharpness.score(nominal)
    assert nominal_scores.dtype == np.float32 and nominal_scores.shape == (len(nominal),)
    for axis in (1, 2):  # a vertical and a horizontal smear
        assert sharpness.score(blur(nominal, axis=axis)).min() > nominal_scores.max() + 3.0
    rng = np.random.default_rng(1)
    noisier = (nominal + rng.normal(0, 12, nominal.shape)).clip(0, 255).astype(np.uint8)
    assert (sharpness.score(noisier) < nominal_scores).all()  # one-sided: more detail is not its concern


def test_a_sharpness_member_joins_a_multi_camera_detector_and_round_trips(sharpness, synth_frames, tmp_path):
    bank, nominal, occluded = synth_frames
    frame_member = make_detector(bank, camera_key=WRIST)
    name = sharpness_member_name(WRIST)
    multi = MultiCameraDetector({WRIST: frame_member, name: sharpness}, {WRIST: 1.0, name: 2.0})
    views = {WRIST: np.concatenate([nominal, blur(nominal), occluded])}
    per_member = multi.score_views(views)
    np.testing.assert_allclose(per_member[name], sharpness.score(views[WRIST]) / 2.0, rtol=1e-6)
    sharpness.threshold_info = {"candidates": {"conformal": {"value": 1.5, "method": "conformal"}}}
    sharpness.threshold = 2.5  # finite: loaded alone, a member is judged by its own threshold
    multi.save_pretrained(tmp_path / "det")
    loaded = load_detector(tmp_path / "det")
    np.testing.assert_array_equal(loaded.score(views), multi.score(views))
    member = load_detector(tmp_path / "det" / "wrist_sharpness")
    assert isinstance(member, SharpnessDetector) and member.camera_key == WRIST
    member.use_threshold("conformal")
    assert member.threshold == 1.5 and member.is_anomalous(blur(nominal)).all()
    with pytest.raises(ValueError, match="must be 'observation.images.wrist_sharpness'"):
        MultiCameraDetector({WRIST: frame_member, "blur": sharpness}, {WRIST: 1.0, "blur": 2.0})

    config_path = tmp_path / "det" / "wrist_sharpness" / "config.json"
    config = json.loads(config_path.read_text())
    config_path.write_text(json.dumps({**config, "scales": [1, 4]}))
    with pytest.raises(ValueError, match="measures detail at scales"):
        SharpnessDetector.from_pretrained(config_path.parent)
    config_path.write_text(json.dumps(config))
    (config_path.parent / STATISTICS_FILE).unlink()
    with pytest.raises(FileNotFoundError, match="copy the whole detector directory"):
        SharpnessDetector.from_pretrained(config_path.parent)
    with pytest.raises(ValueError, match="not a 'sharpness' one"):
        SharpnessDetector.from_pretrained(tmp_path / "det" / "wrist")


def test_bad_inputs_fail_clearly(sharpness, synth_frames):
    bank, nominal, _ = synth_frames
    with pytest.raises(ValueError, match="needs >= 2 nominal frames"):
        SharpnessDetector.fit(bank[:1], camera_key=WRIST, frame_hw=bank.shape[1:3])
    with pytest.raises(ValueError, match="trained on"):
        sharpness.score(nominal[:, :64])
    with pytest.raises(TypeError, match="uint8"):
        sharpness.score(nominal.astype(np.float32))
    with pytest.raises(ValueError, match="8 means and stds"):
        SharpnessDetector(np.zeros(4), np.ones(4), camera_key=WRIST, frame_hw=(128, 128))
    with pytest.raises(ValueError, match="stds > 0"):
        SharpnessDetector(np.zeros(8), np.zeros(8), camera_key=WRIST, frame_hw=(128, 128))
