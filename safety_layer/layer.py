"""SafetyLayer: sits between any LeRobot policy and the robot or env and decides every executed action.

Per step (DESIGN.md, "The safety layer, at run time"): score the newest frame before acting, debounce
the alarm, let the recovery ladder take over the action stream while an anomaly persists, and pass
the policy's gripper command through the majority filter. Whenever a frame cannot be judged (missing,
malformed, NaN, detector failure, too slow) or the policy emits a non-finite action, it holds still:
fail safe, never fail open. `SafetyMonitor` holds that logic without owning a policy, so the same
object backs the LeRobot processor steps in `safety_layer.processor`.
"""

import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from safety_layer.detector.debounce import NofMDebounce
from safety_layer.gripper import GripperFilterConfig, GripperMajorityFilter
from safety_layer.recovery.ladder import RecoveryConfig, RecoveryLadder, RobotLayoutConfig, Stage
from safety_layer.recovery.success_model import SuccessModel

# How a step's event begins when the start check raised the alarm.
START_CHECK_EVENT = "start check"
# How a step's event begins when the release check stopped the gripper from opening.
RELEASE_CHECK_EVENT = "release check"
# How the event of a step that begins a release pause ends, and how that of a step whose alarm ended
# one begins (with " alarm").
RELEASE_PAUSE_EVENT = "release pause"


@runtime_checkable
class AnomalyScorer(Protocol):
    """The detector interface the layer relies on (`safety_layer.detector.AnomalyDetector` and
    `MultiCameraDetector` fit it). A scorer may also have `start_threshold` (float or None), the level
    of the layer's start check; one without it is judged by `threshold` alone. One with
    `has_release_check` true also has `release_ratio(views) -> float`, the release check's score over
    its level (>= 1: the view does not look like a nominal release). One with `history_keys` (a tuple
    of view keys) is handed only those views on the frames it does not score, and none when it is
    empty; one without it is handed all of them."""

    camera_keys: tuple[str, ...]
    threshold: float

    def score_views(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """{camera key: uint8 (B, H, W, 3)} -> {member name: float (B,) scores}, one per member (a camera,
        or a temporal member on one); the frames are anomalous iff the largest score >= threshold."""
        ...

    def make_debouncer(self) -> NofMDebounce: ...

    def reset(self) -> None:
        """A new episode starts (a temporal detector forgets the last one's frames)."""
        ...

    def observe(self, views: dict[str, np.ndarray]) -> None:
        """Frames the layer does not score (detection stride); a temporal detector still needs them."""
        ...


@dataclass
class SafetyLayerConfig:
    layout: RobotLayoutConfig
    gripper: GripperFilterConfig = field(default_factory=GripperFilterConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    # False: no detector and no ladder (the "without the layer" condition); the gripper filter and the
    # NaN-action fail-safe stay, as they are part of executing the policy in the paper.
    detection: bool = True
    state_key: str = "observation.state"
    # (H, W, 3) the detector was trained on; frames of another shape are not judged. None: any shape.
    frame_shape: list[int] | None = None
    # A score that arrives later than this cannot gate the current action: hold still instead.
    detector_latency_budget_s: float = 0.5
    # h_max: control steps per episode, recovery steps included (Alg. 2); None leaves it to the env.
    max_episode_steps: int | None = None
    # Score the frame while the policy computes its action for the same frame, on another thread (torch
    # releases the GIL), so the layer adds little latency. The action is still only executed once its
    # frame is judged nominal; while the ladder is recovering the policy is not run at all.
    concurrent_detection: bool = True
    # Score every n-th frame while the ladder is idle and the debounce window holds no hit, every frame
    # otherwise. A chunked policy (ACT) spends most steps popping its queue, so scoring each frame costs
    # more than the policy; n > 1 trades up to n - 1 frames of detection delay for that cost. The n-th
    # frames are counted in the policy's own steps since its last reset (not in episode steps, which
    # also count holds and recoveries), so with n equal to a chunked policy's n_action_steps every
    # scored idle frame is one the policy plans its next chunk on, and the scoring overlaps with that
    # planning. Skipped frames are still checked (present, right shape, finite), so a camera that stops
    # still stops the arm, and the policy runs inline on them: there is no scoring to overlap with. A
    # release pause scores every frame.
    detection_stride: int = 1
    # Hysteresis: while the ladder recovers, a frame counts as anomalous from this fraction of the
    # threshold on, so a score that hovers just under the alarm level (a bowl still missing, seen from
    # the held pose) does not hand control back early. 1.0 uses the same threshold both ways.
    clear_threshold_fraction: float = 1.0
    # Start check: an episode's first frame (before anything has moved) also raises the alarm on its own
    # when it reaches the detector's `start_threshold`, calibrated on held-out nominal episodes' first
    # frames. A robot standing at its start pose sees far less nominal variation than one in motion, so
    # the all-frames level is lax there: a bowl turned over before the episode began scored under it.
    # The ladder then judges its stages against the all-frames threshold as for any alarm: the start
    # level cannot clear on a layout that is merely unusual, which no recovery changes. No effect with a
    # detector that stores no start level.
    start_check: bool = True
    # Release check: when the (filtered) gripper command is about to open, the frame is also judged
    # against the frames at which nominal executions opened it (`safety_layer.detector.release`); at or
    # over that level the gripper stays closed, the arm holds still and the ladder starts on the alarm.
    # Letting go cannot be undone, and a bowl moved during the transport could look nominal to the
    # all-frames bank until the apple lies on the table. Off by default: on octo's bowl runs it won as
    # many episodes as it lost (docs/results-history.md). No effect with a detector that has no release
    # check.
    release_check: bool = False
    # Release pause (s): when the (filtered) gripper command first says open, keep that step's motion with
    # the gripper closed, then hold still this long while the detector goes on judging frames, and let go
    # there. An anomaly that begins during the approach (a bowl starting to slide) often reaches the
    # alarm a step or two after the policy decides to let go, which cannot be undone; the pause lets
    # that alarm come first. The policy is not run during the pause. 0: let go at once.
    release_pause_s: float = 0.0

    def __post_init__(self):
        if not self.release_pause_s >= 0.0:
            raise ValueError(f"release_pause_s must be >= 0 (0 lets go at once), got {self.release_pause_s}")
        if self.detection_stride < 1:
            raise ValueError(f"detection_stride must be >= 1 (1 scores every frame), got {self.detection_stride}")
        if not 0.0 < self.clear_threshold_fraction <= 1.0:
            raise ValueError(f"clear_threshold_fraction must be in (0, 1], got {self.clear_threshold_fraction}")


@dataclass
class StepRecord:
    """One control step's decision: what Rerun logs and the eval metrics are computed from."""

    step: int
    sim_time: float
    score: float = math.nan  # the largest camera score
    threshold: float = math.nan
    camera_scores: dict[str, float] = field(default_factory=dict)  # each member's, when there are several
    anomaly: bool = False
    stage: int = 0
    stage_name: str = "NONE"
    policy_action: list[float] | None = None
    executed_action: list[float] = field(default_factory=list)
    gripper_raw: float = math.nan
    gripper_filtered: float = math.nan
    release_ratio: float = math.nan  # the release check's score over its level, on a step about to let go
    event: str = ""
    fail_safe: str = ""
    layer_s: float = 0.0  # the monitor's own compute (scoring, ladder, filter)
    policy_s: float = 0.0
    step_s: float = 0.0  # wall time from observation to decided action, policy included

    def to_dict(self) -> dict:
        return asdict(self)


class SafetyMonitor:
    """Policy-free core: `observe(obs)` before the policy acts, then `decide(policy_action)`."""

    def __init__(
        self,
        config: SafetyLayerConfig,
        detector: AnomalyScorer | None = None,
        success_model: SuccessModel | None = None,
        on_policy_reset: Callable[[], None] | None = None,
    ):
        if config.detection and detector is None:
            raise ValueError("safety detection is on but no detector was given: pass --detector.path=DIR "
                             "or run with --safety=false")
        self.config, self.detector = config, detector
        self.layout = config.layout
        self.on_policy_reset = on_policy_reset
        self.gripper = GripperMajorityFilter.from_config(config.gripper)
        self.ladder = (RecoveryLadder(config.recovery, config.layout, success_model)
                       if config.detection else None)
        self.debouncer = detector.make_debouncer() if config.detection else None
        self.records: list[StepRecord] = []
        self._pending: StepRecord | None = None
        self._ladder_translation: np.ndarray | None = None
        self._starting = True  # until the policy first drives the arm (the start check's phase)
        self._views: dict[str, np.ndarray] | None = None  # the frames observe() judged, for the release check
        self._release_alarm = False  # the release check stopped the last step; the ladder starts on this one
        self._pause_left: int | None = None  # steps of the release pause still to hold; None: not pausing
        self._executed_gripper = self.gripper.current
        self.policy_steps = 0  # the policy's steps since its last reset: the detection stride's phase

    def reset(self, gripper_prefill: float | None = None, episode_seed: int | None = None) -> None:
        """Starts a new episode (the ladder's per-stage counters keep accumulating); `episode_seed` seeds
        its recovery draws (`RecoveryLadder.reset`)."""
        self.gripper.reset(gripper_prefill)
        if self.ladder is not None:
            self.ladder.reset(episode_seed)
            self.debouncer.reset()
            self.detector.reset()
        self.records = []
        self._pending = None
        self._starting = True
        self._views, self._release_alarm, self._pause_left = None, False, None
        self._executed_gripper = self.gripper.current
        self.policy_steps = 0

    @property
    def release_pausing(self) -> bool:
        """Whether the next step belongs to a release pause (the policy is not run on it)."""
        return self._pause_left is not None

    @property
    def start_level(self) -> float | None:
        """The start check's level, or None when it is off or the detector stores none."""
        if self.ladder is None or not self.config.start_check:
            return None
        return getattr(self.detector, "start_threshold", None)

    @property
    def release_check_on(self) -> bool:
        return (self.ladder is not None and self.config.release_check
                and getattr(self.detector, "has_release_check", False))

    @property
    def budget_spent(self) -> bool:
        h_max = self.config.max_episode_steps
        return h_max is not None and len(self.records) >= h_max

    # ---- observation side -------------------------------------------------------------------
    def observe(self, observation: dict) -> bool:
        """Judges the newest observation; returns whether the policy should produce this step's action."""
        start = time.perf_counter()
        step = len(self.records)
        record = StepRecord(step=step, sim_time=step / self.layout.fps)
        self._pending, self._ladder_translation, self._views = record, None, None
        if self.budget_spent:
            record.fail_safe = f"episode budget h_max={self.config.max_episode_steps} spent"
            record.event = f"{record.fail_safe} -> hold still"
            return False
        if self.ladder is None:
            self._check_batch(observation)
            record.layer_s = time.perf_counter() - start
            return True
        # The level this frame is judged against (logged as the threshold, so the timeline shows why the
        # layer acted): the start level while nothing has moved yet, else the alarm threshold, or the lower
        # clearing level while the ladder recovers.
        alarm_level = float(self.detector.threshold) * (
            1.0 if self.ladder.stage == Stage.NONE else self.config.clear_threshold_fraction)
        start_level = self.start_level if self._starting and self.ladder.stage == Stage.NONE else None
        record.threshold = alarm_level if start_level is None else start_level
        ee_pos, problem = self._read_ee_pos(observation)
        scored = problem is None and self.scores_frame()
        if scored:
            record.score, problem = self._score(observation, record)
        elif problem is None:
            problem = self._observe_unscored(observation)
        if problem is not None:
            record.fail_safe, record.stage = problem, int(self.ladder.stage)
            record.stage_name = self.ladder.stage.name
            record.event = f"cannot judge: {problem} -> hold still"
            record.layer_s = time.perf_counter() - start
            return False
        # A skipped frame cannot raise the alarm: skipping needs an idle ladder and a window with no hit.
        # The start check judges its frame alone (its level was calibrated on single first frames); the
        # debounce window still takes the frame against the alarm threshold.
        if scored:
            record.anomaly = self.debouncer.update(record.score >= alarm_level) or (
                start_level is not None and record.score >= start_level)
        else:
            record.anomaly = False
        release_alarm, self._release_alarm = self._release_alarm, False
        record.anomaly = record.anomaly or release_alarm
        # A release stopped again after a hand-back goes up the ladder: pausing once more at the same spot
        # would only stop it again.
        decision = self.ladder.step(ee_pos, record.anomaly, recurring=release_alarm)
        record.stage, record.stage_name = int(decision.stage), decision.stage.name
        record.event = decision.event
        if start_level is not None and record.anomaly:  # the idle ladder has just started on it
            record.event = f"{START_CHECK_EVENT} (level {start_level:.3f}): {decision.event}"
        elif release_alarm:
            record.event = f"{RELEASE_CHECK_EVENT} alarm: {decision.event}"
        if decision.translation is None:
            self._starting = False  # the policy drives from this step on
        elif self._pause_left is not None:  # the ladder took over; a release waits for the policy to ask again
            self._pause_left = None
            record.event = f"{RELEASE_PAUSE_EVENT} alarm: {record.event}"
        if decision.reset_policy:
            self.policy_steps = 0
            if self.on_policy_reset is not None:
                self.on_policy_reset()
        self._ladder_translation = decision.translation
        record.layer_s = time.perf_counter() - start
        return decision.translation is None and not self.release_pausing

    def scores_frame(self) -> bool:
        """Whether the next frame will be scored, or only checked."""
        stride = self.config.detection_stride
        return not (stride > 1 and self.policy_steps % stride != 0 and self.ladder.stage == Stage.NONE
                    and not self.debouncer.has_hits and not self.release_pausing)

    def _observe_unscored(self, observation: dict) -> str | None:
        """A skipped frame is still checked, and the views the detector keeps a history of are handed to
        it; the problem, if any. The rest are only checked, not converted or sent, as a chunked policy's
        queue pop costs little more than that (the release check needs them all: it may judge the frame)."""
        kept = None if self.release_check_on else getattr(self.detector, "history_keys", None)
        views, problem = self._camera_views(observation, kept)
        if problem is not None:
            return problem
        self._views = views
        if kept is not None and not kept:
            return None
        try:
            self.detector.observe(views)
        except Exception as error:  # a detector that cannot keep its history cannot judge the next frame
            return f"detector raised {type(error).__name__}: {error}"
        return None

    def _check_batch(self, observation: dict) -> None:
        state = observation.get(self.config.state_key)
        batch = 1 if state is None or state.ndim < 2 else state.shape[0]
        if batch != 1:
            raise ValueError(f"the safety layer runs one env at a time; got batch size {batch}. "
                             "Use --eval.batch_size=1 (safety-eval runs episodes sequentially).")

    def _read_ee_pos(self, observation: dict) -> tuple[np.ndarray | None, str | None]:
        self._check_batch(observation)
        state = observation.get(self.config.state_key)
        if state is None:
            return None, f"missing {self.config.state_key}"
        state = torch.as_tensor(state).detach().cpu().reshape(-1).double().numpy()
        indices = self.layout.ee_pos_state_indices
        if max(indices) >= len(state):
            return None, f"{self.config.state_key} has {len(state)} values, EE indices are {indices}"
        ee_pos = state[indices]
        if not np.all(np.isfinite(ee_pos)):
            return None, "non-finite EE position"
        return ee_pos, None

    def _camera_views(self, observation: dict, kept: tuple[str, ...] | None = None
                      ) -> tuple[dict[str, np.ndarray], str | None]:
        """Every camera the detector judges, as uint8 (1, H, W, 3), and any state it judges them with, as
        float64 (1, S); the first problem found, if any. With `kept`, all are checked but only those
        keys are returned."""
        views = {}
        for key in self.detector.camera_keys:
            keep = kept is None or key in kept
            frame, problem = self._frame(observation, key, convert=keep)
            if problem is not None:
                return views, problem
            if keep:
                views[key] = frame
        for key in getattr(self.detector, "state_keys", ()):
            if key not in observation:
                return views, f"missing {key}, which the detector judges the frames with"
            value = observation[key]
            value = value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)
            value = value.astype(np.float64).reshape(1, -1)
            if not np.isfinite(value).all():
                return views, f"{key} holds NaN or inf"
            if kept is None or key in kept:
                views[key] = value
        return views, None

    def _frame(self, observation: dict, key: str, convert: bool = True) -> tuple[np.ndarray | None, str | None]:
        """One camera as uint8 (1, H, W, 3), undoing preprocess_observation's float CHW; with `convert`
        false only checked (the array returned is then a view of the input, in its own dtype)."""
        if key not in observation:
            cams = sorted(k for k in observation if "image" in k)
            return None, f"missing camera {key} (observation has {cams})"
        frame = observation[key]
        if isinstance(frame, torch.Tensor):
            frame = frame.detach().cpu()
            if frame.ndim == 4 and frame.shape[1] == 3:
                frame = frame.permute(0, 2, 3, 1)
            # One copy for a frame that is kept; every later pass then reads contiguous memory.
            frame = (frame.contiguous() if convert else frame).numpy()
        frame = np.asarray(frame)
        if frame.ndim == 3:
            frame = frame[None]
        if frame.ndim != 4 or frame.shape[0] != 1 or frame.shape[-1] != 3:
            return None, f"camera {key} has shape {tuple(frame.shape)}, expected (1, H, W, 3) or (1, 3, H, W)"
        if self.config.frame_shape is not None and list(frame.shape[1:]) != list(self.config.frame_shape):
            return None, f"camera {key} frame {tuple(frame.shape[1:])} != configured {tuple(self.config.frame_shape)}"
        if frame.dtype == np.uint8:
            return frame, None
        if not np.issubdtype(frame.dtype, np.floating):
            return None, f"camera {key} has dtype {frame.dtype}, expected uint8 or float in [0, 1]"
        if not (frame.min() >= 0.0 and frame.max() <= 1.0):  # also false for NaN; name which it is
            if not np.all(np.isfinite(frame)):
                return None, f"camera {key} frame contains NaN/inf"
            return None, f"camera {key} float frame outside [0, 1]"
        return (np.round(frame * 255.0).astype(np.uint8) if convert else frame), None

    def _score(self, observation: dict, record: StepRecord) -> tuple[float, str | None]:
        views, problem = self._camera_views(observation)
        if problem is not None:
            return math.nan, problem
        self._views = views
        start = time.perf_counter()
        try:
            by_camera = self.detector.score_views(views)
        except Exception as error:  # any detector failure must stop the arm, not crash or pass through
            return math.nan, f"detector raised {type(error).__name__}: {error}"
        latency = time.perf_counter() - start
        if not isinstance(by_camera, dict) or not by_camera:
            return math.nan, f"detector returned {by_camera!r}, not a dict of scores for the views {sorted(views)}"
        camera_scores = {}
        for key, scores in by_camera.items():
            scores = np.asarray(scores, dtype=np.float64).reshape(-1)
            if scores.shape != (1,) or not np.isfinite(scores[0]):
                return math.nan, f"detector returned {scores.tolist()} for one {key} frame"
            camera_scores[key] = float(scores[0])
        if len(camera_scores) > 1:
            record.camera_scores = camera_scores
        score = max(camera_scores.values())
        if latency > self.config.detector_latency_budget_s:
            return score, (f"detector took {latency * 1e3:.0f} ms, over the "
                           f"{self.config.detector_latency_budget_s * 1e3:.0f} ms budget")
        return score, None

    # ---- action side ------------------------------------------------------------------------
    def hold_action(self) -> np.ndarray:
        """Zero relative motion with the gripper kept at its filtered command."""
        action = np.zeros(self.layout.action_dim, dtype=np.float32)
        action[self.layout.gripper_action_index] = self.gripper.current
        return action

    def decide(self, policy_action: torch.Tensor | None, policy_s: float = 0.0) -> torch.Tensor:
        """Returns the (1, A) action to execute and records the step's decision."""
        start = time.perf_counter()
        record = self._pending
        if record is None:
            raise RuntimeError("SafetyMonitor.decide called without observe(): call observe(obs) first")
        self._pending = None
        record.policy_s = policy_s
        if policy_action is not None:
            self.policy_steps += 1
        gripper_index = self.layout.gripper_action_index
        executed = self.hold_action()
        if record.fail_safe:
            pass
        elif self._ladder_translation is not None:
            executed[self.layout.translation_action_indices] = self._ladder_translation
            record.event = record.event or f"{record.stage_name}: recovery motion"
        elif self._pause_left is not None:
            executed = self._release_pause_step(record)
        elif policy_action is None:
            record.fail_safe = "no policy action"
        else:
            raw = policy_action.detach().to("cpu", torch.float32).numpy()
            record.policy_action = raw.reshape(-1).tolist()
            if raw.shape != (1, self.layout.action_dim):
                record.fail_safe = f"policy action shape {raw.shape}, expected (1, {self.layout.action_dim})"
            elif not np.all(np.isfinite(raw)):
                record.fail_safe = "policy emitted a non-finite action"
            else:
                executed = raw[0].copy()
                record.gripper_raw = float(raw[0, gripper_index])
                if self.config.gripper.enabled:
                    executed[gripper_index] = self.gripper(record.gripper_raw)
                record.event = record.event or "policy action executed"
                if self._lets_go(float(executed[gripper_index])):
                    executed = self._begin_release(record, executed)
        if record.fail_safe and not record.event:
            record.event = f"{record.fail_safe} -> hold still"
        record.gripper_filtered = self._executed_gripper = float(executed[gripper_index])
        record.executed_action = executed.tolist()
        record.layer_s += time.perf_counter() - start
        self.records.append(record)
        out = torch.from_numpy(executed)[None]
        return out.to(policy_action.device) if policy_action is not None else out

    def _lets_go(self, gripper_command: float) -> bool:
        """Whether this command opens a gripper the last executed action kept closed."""
        open_from = self.config.gripper.open_threshold
        return self.ladder is not None and gripper_command >= open_from > self._executed_gripper

    def _begin_release(self, record: StepRecord, executed: np.ndarray) -> np.ndarray:
        """The action on the step the policy first lets go: with a release pause, its motion with the
        gripper kept closed (the pause follows); else the release, checked when the check is on."""
        steps = round(self.config.release_pause_s * self.layout.fps)
        if steps == 0:
            return self._let_go(record, executed)
        self.gripper.reset(prefill=self._executed_gripper)  # holding still keeps the gripper closed
        executed[self.layout.gripper_action_index] = self._executed_gripper
        self._pause_left = steps
        record.event += f"; {RELEASE_PAUSE_EVENT}: hold still for {steps} steps, gripper kept closed"
        return executed

    def _release_pause_step(self, record: StepRecord) -> np.ndarray:
        """A step of the release pause whose frame was judged nominal: hold still, and on its last step
        let go (through the release check when it is on)."""
        self._pause_left -= 1
        if self._pause_left > 0:
            record.event = record.event or f"{RELEASE_PAUSE_EVENT}: hold still ({self._pause_left} to go)"
            return self.hold_action()
        self._pause_left = None
        self.gripper.reset(prefill=self.config.gripper.open_value)  # the policy's open votes stand
        record.event = record.event or f"{RELEASE_PAUSE_EVENT} over, frames nominal: let go"
        return self._let_go(record, self.hold_action())

    def _let_go(self, record: StepRecord, executed: np.ndarray) -> np.ndarray:
        """The release itself, through the release check when it is on."""
        return self._check_release(record, executed) if self.release_check_on else executed

    def _check_release(self, record: StepRecord, executed: np.ndarray) -> np.ndarray:
        """The action to execute on a step about to let go: as decided when the frame looks like a nominal
        release, else (or when the check cannot judge it) hold still with the gripper kept closed."""
        try:
            record.release_ratio = float(self.detector.release_ratio(self._views))
            problem = None if math.isfinite(record.release_ratio) else f"release check returned {record.release_ratio}"
        except Exception as error:  # a release that cannot be judged does not happen
            problem = f"release check raised {type(error).__name__}: {error}"
        if problem is None and record.release_ratio < 1.0:
            record.event += f"; {RELEASE_CHECK_EVENT} passed (ratio {record.release_ratio:.2f})"
            return executed
        self.gripper.reset(prefill=self._executed_gripper)  # the filter's open votes no longer stand
        if problem is not None:
            record.fail_safe = problem
            record.event = f"{problem} -> hold still, gripper kept closed"
        else:
            self._release_alarm = True
            record.anomaly = True
            record.event = (f"{RELEASE_CHECK_EVENT} (ratio {record.release_ratio:.2f} >= 1): not a nominal release "
                            "-> keep the gripper closed, hold still")
        return self.hold_action()


class SafetyLayer:
    """A LeRobot policy with its processors, guarded by a `SafetyMonitor`.

    `select_action` takes the observation in LeRobot format after `preprocess_observation` (and the
    env preprocessor), i.e. what `lerobot-eval`'s rollout hands the policy preprocessor, and returns
    the unnormalized (1, A) action to give the env postprocessor.
    """

    def __init__(self, policy, preprocessor, postprocessor, monitor: SafetyMonitor):
        self.policy, self.preprocessor, self.postprocessor = policy, preprocessor, postprocessor
        self.monitor = monitor
        monitor.on_policy_reset = self.reset_policy
        self._policy_thread: ThreadPoolExecutor | None = None

    @classmethod
    def build(cls, policy, preprocessor, postprocessor, config: SafetyLayerConfig,
              detector: AnomalyScorer | None = None, success_model: SuccessModel | None = None) -> "SafetyLayer":
        return cls(policy, preprocessor, postprocessor, SafetyMonitor(config, detector, success_model))

    @property
    def records(self) -> list[StepRecord]:
        return self.monitor.records

    def reset_policy(self) -> None:
        """Clears the policy's queued actions and observation history, planned before the interruption."""
        self.policy.reset()
        self.preprocessor.reset()
        self.postprocessor.reset()

    def reset(self, gripper_prefill: float | None = None, episode_seed: int | None = None) -> None:
        self.reset_policy()
        self.monitor.reset(gripper_prefill, episode_seed)

    def close(self) -> None:
        if self._policy_thread is not None:
            self._policy_thread.shutdown(wait=True)
            self._policy_thread = None

    def select_action(self, observation: dict) -> torch.Tensor:
        start = time.perf_counter()
        ladder = self.monitor.ladder
        # Overlap only pays when the frame is scored: handing a queue pop to a thread costs more than it.
        if (self.monitor.config.concurrent_detection and ladder is not None and ladder.stage == Stage.NONE
                and not self.monitor.release_pausing and self.monitor.scores_frame()):
            action, policy_s = self._judge_while_policy_runs(observation)
        else:
            action, policy_s = None, 0.0
            if self.monitor.observe(observation):
                action, policy_s = self._policy_action(observation)
        decided = self.monitor.decide(action, policy_s=policy_s)
        self.monitor.records[-1].step_s = time.perf_counter() - start
        return decided

    def _policy_action(self, observation: dict) -> tuple[torch.Tensor, float]:
        start = time.perf_counter()
        with torch.inference_mode():
            action = self.postprocessor(self.policy.select_action(self.preprocessor(observation)))
        return action, time.perf_counter() - start

    def _judge_while_policy_runs(self, observation: dict) -> tuple[torch.Tensor | None, float]:
        """The policy acts on a worker thread while this thread judges the same frame. An action whose
        frame is not judged nominal is discarded, and so is a policy error on such a frame (a frame
        that could not be judged may well break the policy too). Only called while the ladder is idle,
        where a step can raise an alarm but never resets the policy, so no reset races the policy call."""
        if self._policy_thread is None:
            self._policy_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="safety-policy")
        future = self._policy_thread.submit(self._policy_action, observation)
        try:
            use_policy = self.monitor.observe(observation)
        finally:
            policy_error = future.exception()  # waits for the policy call
        if not use_policy:
            if policy_error is None:
                self.monitor.policy_steps += 1  # its action is discarded, but the policy's queue moved on
            return None, 0.0
        if policy_error is not None:
            raise policy_error
        return future.result()
