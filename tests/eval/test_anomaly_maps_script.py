"""eval/anomaly_maps.py: pixel AUROC and cost of a detector's anomaly maps on a dataset with masks."""

import json
import sys

import numpy as np


def test_the_script_reports_pixel_auroc_per_type_and_the_cost_side_by_side(tmp_path, monkeypatch, capsys):
    import anomaly_maps
    from detector_kit import make_detector
    from synth_data import TYPE_NAMES, make_synthetic_dataset, nominal_frame

    from safety_layer.detector.patch_bank import PatchBank

    data = tmp_path / "masked"
    make_synthetic_dataset(data, n_episodes=4, episode_len=8, anomalous=True, seed=2, repo_id="local/masked",
                           masks=True)
    rng = np.random.default_rng(0)
    bank = np.stack([nominal_frame(rng, rng.uniform(-0.1, 0.1, 2)) for _ in range(16)])
    det = make_detector(bank, image_size=64, feature_layer="layer2")
    det.patch_bank = PatchBank.build(det.feature_maps(bank), size=1000)
    det.save_pretrained(tmp_path / "det")
    out = tmp_path / "result.json"
    monkeypatch.setattr(sys, "argv", ["anomaly_maps.py", "--detector", str(tmp_path / "det"), "--dataset", str(data),
                                      "--repeats", "2", "--out", str(out)])
    anomaly_maps.main()
    result = json.loads(out.read_text())
    assert json.loads(capsys.readouterr().out) == result
    auroc = result["pixel_auroc"]
    assert set(auroc["per_type"]) <= set(TYPE_NAMES) and auroc["per_type"]
    assert 0.5 < auroc["pooled"] <= 1.0 and auroc["frames"]["anomalous"] > 0
    cost = result["cost"]
    assert cost["cameras_mapped"] == ["observation.images.wrist"] and cost["anomaly_maps_ms_per_call"] > 0
    assert cost["score_ms_per_step_with_patch_banks"] > 0 and cost["score_ms_per_step_without_patch_banks"] > 0
