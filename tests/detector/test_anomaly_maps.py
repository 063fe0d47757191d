"""Per-patch anomaly maps: the patch bank, where a map peaks, its artifact and its place off the score path."""

import json

import numpy as np
import pytest
import torch
from detector_kit import make_detector
from synth_data import add_occluder

from safety_layer import AnomalyDetector
from safety_layer.detector.artifact import ArtifactError
from safety_layer.detector.localization import pixel_auroc
from safety_layer.detector.patch_bank import PATCH_BANK_FILE, PatchBank, patch_features

BOX = (30, 30, 40, 40)  # y0, x0, h, w of the pasted occluder


@pytest.fixture(scope="module")
def mapped(synth_frames):
    """A layer2 detector with a patch bank of its bank frames, calibrated on held-out nominal frames."""
    bank, nominal, _ = synth_frames
    det = make_detector(bank, image_size=128, feature_layer="layer2")
    det.patch_bank = PatchBank.build(det.feature_maps(bank), size=2000, seed=0)
    det.patch_bank.calibrate(det.feature_maps(nominal[:6]), 0.99)
    return det


def _occluded(nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(5)
    frames = np.stack([add_occluder(rng, f, 1 + i % 2, BOX) for i, f in enumerate(nominal)])
    masks = np.zeros(nominal.shape[:3], bool)
    y0, x0, h, w = BOX
    masks[:, y0:y0 + h, x0:x0 + w] = True
    return frames, masks


def test_patch_features_average_each_3x3_neighbourhood():
    maps = torch.zeros(1, 2, 5, 5)
    maps[0, :, 2, 2] = 9.0
    patches = patch_features(maps)
    assert patches.shape == (1, 5, 5, 2)
    assert patches[0, 2, 2, 0] == pytest.approx(1.0) and patches[0, 1, 1, 0] == pytest.approx(1.0)
    assert patches[0, 0, 0, 0] == 0.0


@pytest.mark.parametrize("sampling", ["random", "coreset"])
def test_a_bank_keeps_at_most_its_size_of_z_scored_patches(sampling):
    maps = torch.randn(6, 8, 4, 4) * 3 + 5
    bank = PatchBank.build(maps, size=40, sampling=sampling, seed=1)
    assert len(bank) == 40 and bank.dim == 8
    assert torch.allclose(bank.mean, patch_features(maps).flatten(0, 2).mean(0))
    # A patch of the bank itself is at distance 0 from it.
    assert PatchBank.build(maps, size=10_000).raw_distances(maps).max() < 1e-3


def test_the_map_covers_the_frame_and_peaks_where_the_anomaly_is_pasted(mapped, synth_frames):
    _, nominal, _ = synth_frames
    frames, masks = _occluded(nominal[6:])
    heat = mapped.anomaly_map(frames)
    assert heat.shape == frames.shape[:3] and heat.dtype == np.float32
    y0, x0, h, w = BOX
    near = np.zeros(masks.shape[1:], bool)  # the occluder and one patch (layer2's stride, 8 px) around it
    near[y0 - 8:y0 + h + 8, x0 - 8:x0 + w + 8] = True
    for frame_heat, frame_mask in zip(heat, masks, strict=True):
        peak = np.unravel_index(np.argmax(frame_heat), frame_heat.shape)
        assert near[peak], f"peak at {peak}, away from the occluder {BOX}"
        assert pixel_auroc(frame_heat, frame_mask) > 0.9
    # Nominal frames stay near the unit the held-out nominal patches set; the occluder far above it.
    assert np.quantile(mapped.anomaly_map(nominal[6:]), 0.5) < 1.0 < heat[masks].mean()


def test_scores_are_unchanged_by_the_patch_bank_and_by_mapping(synth_frames, mapped):
    _, nominal, occluded = synth_frames
    frames = np.concatenate([nominal, occluded])
    before = mapped.score(frames)
    mapped.anomaly_map(frames)
    np.testing.assert_array_equal(mapped.score(frames), before)
    patch_bank, mapped.patch_bank = mapped.patch_bank, None
    try:
        np.testing.assert_array_equal(mapped.score(frames), before)
    finally:
        mapped.patch_bank = patch_bank


def test_the_map_stays_inside_the_region_of_interest(synth_frames):
    bank, nominal, _ = synth_frames
    det = make_detector(bank[:20], image_size=64, feature_layer="layer2", roi=(0.5, 0.0, 1.0, 1.0))
    det.patch_bank = PatchBank.build(det.feature_maps(bank[:20]), size=500)
    heat = det.anomaly_map(nominal[:2])
    assert (heat[:, :64] == 0).all() and (heat[:, 64:] > 0).any()


def test_the_patch_bank_survives_save_and_load(mapped, synth_frames, tmp_path):
    _, nominal, _ = synth_frames
    mapped.save_pretrained(tmp_path)
    assert json.loads((tmp_path / "config.json").read_text())["patch_bank"]["unit"] == pytest.approx(mapped.patch_bank.unit)
    loaded = AnomalyDetector.from_pretrained(tmp_path)
    np.testing.assert_allclose(loaded.anomaly_map(nominal[:3]), mapped.anomaly_map(nominal[:3]), rtol=1e-5, atol=1e-5)
    assert set(loaded.anomaly_maps({mapped.camera_key: nominal[:1]})) == {mapped.camera_key}


def test_a_detector_without_a_patch_bank_maps_nothing_and_says_why(mapped, synth_frames, tmp_path):
    _, nominal, _ = synth_frames
    patch_bank, mapped.patch_bank = mapped.patch_bank, None
    try:
        mapped.save_pretrained(tmp_path)
    finally:
        mapped.patch_bank = patch_bank
    loaded = AnomalyDetector.from_pretrained(tmp_path)
    assert not (tmp_path / PATCH_BANK_FILE).exists() and "patch_bank" not in json.loads((tmp_path / "config.json").read_text())
    assert loaded.patch_bank is None and loaded.anomaly_maps({mapped.camera_key: nominal[:1]}) == {}
    with pytest.raises(ValueError, match="no patch bank"):
        loaded.anomaly_map(nominal[:1])


@pytest.mark.parametrize("corrupt, message", [
    (lambda d, cfg, t: t.update(features=t["features"][:, :5]), "features"),
    (lambda d, cfg, t: t["mean"].__setitem__(0, float("nan")), "NaN"),
    (lambda d, cfg, t: cfg["patch_bank"].update(unit=float("inf")), "patch_bank.unit"),
    (lambda d, cfg, t: cfg["patch_bank"].update(unit=0.0), "patch_bank.unit"),
    (lambda d, cfg, t: (d / PATCH_BANK_FILE).unlink(), "missing"),
])
def test_a_damaged_patch_bank_fails_at_load_naming_file_and_field(mapped, tmp_path, corrupt, message):
    from safetensors.torch import load_file, save_file

    mapped.save_pretrained(tmp_path)
    cfg = json.loads((tmp_path / "config.json").read_text())
    tensors = load_file(str(tmp_path / PATCH_BANK_FILE))
    corrupt(tmp_path, cfg, tensors)
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    if (tmp_path / PATCH_BANK_FILE).exists():
        save_file({k: v.contiguous() for k, v in tensors.items()}, str(tmp_path / PATCH_BANK_FILE))
    with pytest.raises((ArtifactError, FileNotFoundError), match=message):
        AnomalyDetector.from_pretrained(tmp_path)


def test_a_multi_camera_detector_maps_each_localising_members_camera_it_is_given(mapped, synth_frames):
    from safety_layer import MultiCameraDetector

    _, nominal, _ = synth_frames
    scene = AnomalyDetector(mapped.backbone, mapped.bank, arch="resnet18", camera_key="observation.images.scene",
                            frame_hw=mapped.frame_hw, image_size=mapped.image_size, patch_bank=mapped.patch_bank)
    multi = MultiCameraDetector({mapped.camera_key: mapped, scene.camera_key: scene},
                                {mapped.camera_key: 1.0, scene.camera_key: 1.0})
    frames, _ = _occluded(nominal[6:8])
    maps = multi.anomaly_maps({mapped.camera_key: frames, scene.camera_key: nominal[6:8]})
    np.testing.assert_array_equal(maps[mapped.camera_key], mapped.anomaly_map(frames))
    assert maps[scene.camera_key].max() < maps[mapped.camera_key].max()
    assert set(multi.anomaly_maps({scene.camera_key: nominal[6:8]})) == {scene.camera_key}
