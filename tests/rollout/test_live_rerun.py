"""--display_data=true: the guard's decisions go to the recording LeRobot's live viewer shows."""

import math

import rerun as rr

from safety_layer.recovery.ladder import Stage
from safety_layer.rollout.live_rerun import LiveRerun
from safety_layer.step_record import FailSafe, StepRecord


def test_score_threshold_stage_and_events_reach_the_global_recording(tmp_path):
    rr.init("rollout_test")
    path = tmp_path / "live.rrd"
    rr.save(path)
    live = LiveRerun()
    nominal = StepRecord(step=0, sim_time=0.0, score=0.4, threshold=1.0, event="policy action executed")
    held = StepRecord(step=1, sim_time=0.1, score=math.nan, threshold=1.0, stage=Stage.ER1)
    held.hold_still(FailSafe.DETECTOR_ERROR, "detector raised")
    held.event = "cannot judge: detector raised -> hold still"
    live.step(nominal)
    live.step(held)
    live.event("gave up: holding until an operator acknowledges", held)
    rr.disconnect()
    data = path.read_bytes()
    for entity in (b"safety/score", b"safety/threshold", b"safety/recovery_stage", b"events"):
        assert entity in data
    assert b"gave up: holding" in data and b"cannot judge: detector raised" in data
