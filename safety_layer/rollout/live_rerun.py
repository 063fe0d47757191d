"""Live Rerun logging of the guard's decisions beside LeRobot's own `--display_data` logging: the same
global recording and timeline, under the entity paths of safety_layer.rerun_log's recordings (score
against threshold, alarm, recovery stage, the envelope's clamps, events)."""

import math

import rerun as rr

from safety_layer.step_record import StepRecord


class LiveRerun:
    """A `GuardListener` logging to the recording LeRobot's `init_rerun` opened."""

    def step(self, record: StepRecord) -> None:
        if not math.isnan(record.score):
            rr.log("safety/score", rr.Scalars(record.score))
        for key, score in record.camera_scores.items():
            rr.log(f"safety/camera_score/{key.rsplit('.', 1)[-1]}", rr.Scalars(score))
        if not math.isnan(record.threshold):
            rr.log("safety/threshold", rr.Scalars(record.threshold))
        rr.log("safety/anomaly", rr.Scalars(float(record.anomaly)))
        rr.log("safety/recovery_stage", rr.Scalars(float(record.stage)))
        rr.log("safety/envelope_clamped", rr.Scalars(float(len(record.clamped))))
        if record.fail_safe is not None or record.stage or record.event not in ("", "policy action executed"):
            level = rr.TextLogLevel.WARN if record.fail_safe is not None or record.stage else rr.TextLogLevel.INFO
            rr.log("events", rr.TextLog(f"[{record.stage.name}] {record.event}", level=level))

    def event(self, text: str, record: StepRecord | None) -> None:
        rr.log("events", rr.TextLog(text, level=rr.TextLogLevel.WARN))
