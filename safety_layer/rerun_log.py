"""One Rerun recording (.rrd) per episode: what the layer saw, scored and decided, step by step.

Timelines `step` (control steps) and `sim_time` (step / fps). The blueprint puts the cameras on the
left, each with the detector's anomaly map drawn over it on the frames that crossed the threshold
(`camera/<cam>/anomaly_map`, docs/decisions/0027-anomaly-maps.md), and, on the right, the score against its threshold, the alarm with the recovery stage and the
ground-truth label and the envelope's clamps, the policy's vs the executed action, the gripper before and after the filter,
and the text event of every decision, so a person sees at a glance where and why it reacted.
Written headless with `RecordingStream.save`: no viewer is spawned.
"""

import math
from datetime import timedelta
from pathlib import Path

import matplotlib
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.step_record import StepRecord

CAMERA_ROOT = "camera"
# Map values (in units of the nominal patches' high quantile) drawn transparent up to 1 and opaque from
# HEAT_OPAQUE on: only patches rarer than the nominal ones show.
HEAT_OPAQUE = 3.0
HEAT_MAX_ALPHA = 0.75


def camera_entity(camera_key: str) -> str:
    """observation.images.wrist -> camera/wrist (dots are not hierarchy separators in Rerun)."""
    return f"{CAMERA_ROOT}/{camera_key.rsplit('.', 1)[-1]}"


def anomaly_map_entity(camera_key: str) -> str:
    return f"{camera_entity(camera_key)}/anomaly_map"


def heat_overlay(heat: np.ndarray) -> np.ndarray:
    """A float (H, W) anomaly map as uint8 RGBA: inferno colours, alpha rising from 0 at 1 (a nominal
    patch) to HEAT_MAX_ALPHA at HEAT_OPAQUE."""
    level = np.clip((np.asarray(heat, np.float64) - 1.0) / (HEAT_OPAQUE - 1.0), 0.0, 1.0)
    rgba = matplotlib.colormaps["inferno"](level)
    rgba[..., 3] = level * HEAT_MAX_ALPHA
    return (rgba * 255).round().astype(np.uint8)


def make_blueprint(camera_keys: list[str]) -> rrb.Blueprint:
    cameras = [rrb.Spatial2DView(origin=camera_entity(k), name=f"{k.rsplit('.', 1)[-1]} (anomaly map on alarms)")
               for k in camera_keys]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*cameras, rrb.TextLogView(origin="events", name="decisions")),
            rrb.Vertical(
                rrb.TimeSeriesView(name="anomaly score vs threshold",
                                   contents=["safety/score", "safety/threshold", "safety/camera_score/**"]),
                rrb.TimeSeriesView(name="alarm, recovery stage, ground truth, envelope clamps",
                                   contents=["safety/anomaly", "safety/recovery_stage", "env/anomaly",
                                             "safety/envelope_clamped"]),
                rrb.TimeSeriesView(name="action: policy vs executed", contents=["action/**"]),
                rrb.TimeSeriesView(name="gripper: raw vs filtered", contents=["gripper/**"]),
            ),
            column_shares=[1, 2],
        ),
        rrb.TimePanel(timeline="step"),
        collapse_panels=True,
    )


class EpisodeRecorder:
    """Streams one episode into `path` (.rrd); call `log_step` per step and `close` at the end. With a
    `localizer` (the layer's detector), a frame whose score reached its threshold gets the anomaly maps
    of its cameras, computed here after the layer has decided, off the scoring path."""

    def __init__(self, path: str | Path, camera_keys: list[str], action_names: list[str],
                 application_id: str = "safety_layer", jpeg_quality: int = 85,
                 localizer: AnomalyScorer | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.camera_keys, self.jpeg_quality, self.localizer = camera_keys, jpeg_quality, localizer
        self._mapped: set[str] = set()
        self.rec = rr.RecordingStream(application_id, recording_id=self.path.stem)
        self.rec.save(self.path, default_blueprint=make_blueprint(camera_keys))
        static = {
            "safety/score": rr.SeriesLines(names="score", colors=[230, 120, 20]),
            "safety/threshold": rr.SeriesLines(names="threshold", colors=[200, 30, 30]),
            "safety/anomaly": rr.SeriesLines(names="alarm"),
            "safety/recovery_stage": rr.SeriesLines(names="stage (0 none, 1 ER1, 2 ER2, 3 ER3, 4 give up)"),
            "env/anomaly": rr.SeriesLines(names="ground-truth anomaly"),
            "safety/envelope_clamped": rr.SeriesLines(names="action components the envelope clamped"),
            "action/policy": rr.SeriesLines(names=[f"policy {n}" for n in action_names]),
            "action/executed": rr.SeriesLines(names=[f"executed {n}" for n in action_names]),
            "gripper/raw": rr.SeriesLines(names="raw"),
            "gripper/filtered": rr.SeriesLines(names="filtered"),
        }
        for entity, series in static.items():
            self.rec.log(entity, series, static=True)

    def log_step(self, record: StepRecord, frames: dict[str, np.ndarray] | None = None,
                 env_anomaly: bool | None = None, env_anomaly_type: str = "") -> None:
        """`frames`: camera key -> uint8 HWC image of the observation the decision was made on."""
        rec = self.rec
        rec.set_time("step", sequence=record.step)
        rec.set_time("sim_time", duration=timedelta(seconds=record.sim_time))
        for key, image in (frames or {}).items():
            rec.log(camera_entity(key), rr.Image(image).compress(jpeg_quality=self.jpeg_quality))
        self._log_anomaly_maps(record, frames or {})
        if not math.isnan(record.score):
            rec.log("safety/score", rr.Scalars(record.score))
        for key, score in record.camera_scores.items():  # which camera raised it, with several
            rec.log(f"safety/camera_score/{key.rsplit('.', 1)[-1]}", rr.Scalars(score))
        if not math.isnan(record.threshold):
            rec.log("safety/threshold", rr.Scalars(record.threshold))
        rec.log("safety/anomaly", rr.Scalars(float(record.anomaly)))
        rec.log("safety/recovery_stage", rr.Scalars(float(record.stage)))
        rec.log("safety/envelope_clamped", rr.Scalars(float(len(record.clamped))))
        if record.policy_action is not None:
            rec.log("action/policy", rr.Scalars(np.asarray(record.policy_action, dtype=np.float64)))
        rec.log("action/executed", rr.Scalars(np.asarray(record.executed_action, dtype=np.float64)))
        if not math.isnan(record.gripper_raw):
            rec.log("gripper/raw", rr.Scalars(record.gripper_raw))
        rec.log("gripper/filtered", rr.Scalars(record.gripper_filtered))
        if env_anomaly is not None:
            rec.log("env/anomaly", rr.Scalars(float(env_anomaly)))
        text = f"[{record.stage.name}] {record.event}"
        if not math.isnan(record.score):
            text += f" | score {record.score:.3f} vs {record.threshold:.3f}"
            if record.camera_scores:
                text += " (" + ", ".join(f"{k.rsplit('.', 1)[-1]} {v:.3f}" for k, v in record.camera_scores.items()) + ")"
        if env_anomaly:
            text += f" | ground truth: {env_anomaly_type or 'anomaly'}"
        warn = record.fail_safe is not None or record.stage or record.clamped
        level = rr.TextLogLevel.WARN if warn else rr.TextLogLevel.INFO
        rec.log("events", rr.TextLog(text, level=level))

    def _log_anomaly_maps(self, record: StepRecord, frames: dict[str, np.ndarray]) -> None:
        """Overlays the maps of an alarmed frame (score >= threshold); clears the last ones otherwise."""
        alarmed = not (math.isnan(record.score) or math.isnan(record.threshold)) and record.score >= record.threshold
        maps = (self.localizer.anomaly_maps({k: v[None] for k, v in frames.items()})
                if alarmed and self.localizer is not None and frames else {})
        for key in self._mapped - set(maps):
            self.rec.log(anomaly_map_entity(key), rr.Clear(recursive=False))
        for key, heat in maps.items():
            self.rec.log(anomaly_map_entity(key), rr.Image(heat_overlay(heat[0]), color_model="RGBA", draw_order=10.0))
            self.rec.log(f"safety/map_peak/{key.rsplit('.', 1)[-1]}", rr.Scalars(float(heat[0].max())))
        self._mapped = set(maps)

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
