"""The Rerun recording overlays a real detector's anomaly maps on the frames that crossed the threshold."""

import numpy as np
import pytest
from detector_kit import make_detector
from rerun.experimental import RrdReader

from safety_layer.detector.patch_bank import PatchBank
from safety_layer.rerun_log import EpisodeRecorder, anomaly_map_entity, heat_overlay
from safety_layer.step_record import StepRecord

WRIST = "observation.images.wrist"


def _logged_steps(path) -> dict[tuple[str, str], list[int]]:
    """{(entity, column): steps it was logged at} of a saved recording's temporal data."""
    out: dict[tuple[str, str], list[int]] = {}
    for chunk in RrdReader(path).store().stream().to_chunks():
        batch = chunk.to_record_batch()
        if chunk.is_static or "step" not in batch.schema.names:
            continue
        steps = batch.column("step").to_pylist()
        for name in batch.schema.names:
            if ":" in name:
                values = batch.column(name).to_pylist()
                out.setdefault((chunk.entity_path, name), []).extend(s for s, v in zip(steps, values, strict=True)
                                                                       if v is not None)
    return out


def test_heat_overlay_is_transparent_on_nominal_patches_and_opaque_on_rare_ones():
    rgba = heat_overlay(np.array([[0.5, 1.0], [2.0, 10.0]]))
    assert rgba.shape == (2, 2, 4) and rgba.dtype == np.uint8
    assert rgba[0, 0, 3] == rgba[0, 1, 3] == 0 and 0 < rgba[1, 0, 3] < rgba[1, 1, 3]


@pytest.fixture(scope="module")
def localizer(synth_frames):
    bank = synth_frames[0][:20]
    det = make_detector(bank, image_size=64, feature_layer="layer2")
    det.patch_bank = PatchBank.build(det.feature_maps(bank), size=500)
    return det


@pytest.mark.parametrize("localize", [True, False])
def test_alarmed_frames_get_an_overlay_that_clears_on_the_next_nominal_frame(synth_frames, localizer, tmp_path,
                                                                             localize):
    _, nominal, occluded = synth_frames
    path = tmp_path / "episode.rrd"
    recorder = EpisodeRecorder(path, [WRIST], ["x"], localizer=localizer if localize else None)
    scores = [0.2, 1.5, 1.7, 0.3]  # steps 1 and 2 cross the threshold
    for step, score in enumerate(scores):
        frame = occluded[0] if score >= 1.0 else nominal[0]
        recorder.log_step(StepRecord(step=step, sim_time=step / 10, score=score, threshold=1.0,
                                     camera_scores={WRIST: score}, executed_action=[0.0]), {WRIST: frame})
    recorder.close()
    logged = _logged_steps(path)
    entity = "/" + anomaly_map_entity(WRIST)
    assert logged[("/camera/wrist", "EncodedImage:blob")] == [0, 1, 2, 3]  # the existing entities stay
    assert logged[("/safety/score", "Scalars:scalars")] == [0, 1, 2, 3]
    if localize:
        assert logged[(entity, "Image:buffer")] == [1, 2]
        assert logged[(entity, "Clear:is_recursive")] == [3]
        assert logged[("/safety/map_peak/wrist", "Scalars:scalars")] == [1, 2]
    else:
        assert not any(e == entity for e, _ in logged)
    assert RrdReader(path).blueprints(), "the recording carries its default blueprint"
