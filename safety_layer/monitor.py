"""SafetyMonitor: the policy-free core of the safety layer, which decides every executed action.

Per step: score the newest frame before acting, debounce the alarm, let the recovery ladder take over the
action stream while an anomaly persists, and pass the policy's gripper command through the majority
filter. Whenever a frame cannot be judged (missing, malformed, NaN, detector failure, too slow) or the
policy emits an unusable action, it holds still: fail safe, never fail open. It owns no policy, so the
same object backs `SafetyLayer` and the LeRobot processor steps in `safety_layer.processor`.
"""

import math
import time
from collections.abc import Callable

import numpy as np
import torch

from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.gripper import GripperMajorityFilter
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.observation_checks import check_batch, detector_views, read_ee_pos
from safety_layer.recovery.ladder import RecoveryLadder, Stage
from safety_layer.recovery.success_model import SuccessModel
from safety_layer.step_record import AlarmSource, Decision, FailSafe, Release, StepRecord

# A reason to hold still: its kind and what was found.
Problem = tuple[FailSafe, str]


class SafetyMonitor:
    """`observe(obs)` before the policy acts, then `decide(policy_action)`; `records` holds the episode's steps."""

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
        self._pause_left = None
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
        return self.detector.start_threshold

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
        self._pending, self._ladder_translation = record, None
        if self.budget_spent:
            record.hold_still(FailSafe.BUDGET_SPENT, f"episode budget h_max={self.config.max_episode_steps} spent")
            record.event = f"{record.fail_safe_detail} -> hold still"
            return False
        if self.ladder is None:
            check_batch(observation, self.config.state_key)
            record.layer_s = time.perf_counter() - start
            return True
        # The level this frame is judged against (logged as the threshold, so the timeline shows why the
        # layer acted): the start level while nothing has moved yet, else the alarm threshold.
        alarm_level = float(self.detector.threshold)
        start_level = self.start_level if self._starting and self.ladder.stage == Stage.NONE else None
        record.threshold = alarm_level if start_level is None else start_level
        ee_pos, bad_state = read_ee_pos(observation, self.config.state_key, self.layout.ee_pos_state_indices)
        problem = None if bad_state is None else (FailSafe.BAD_OBSERVATION, bad_state)
        scored = problem is None and self.scores_frame()
        if scored:
            record.score, problem = self._score(observation, record)
        elif problem is None:
            problem = self._observe_unscored(observation)
        if problem is not None:
            record.hold_still(*problem)
            record.stage = self.ladder.stage
            record.event = f"cannot judge: {record.fail_safe_detail} -> hold still"
            record.layer_s = time.perf_counter() - start
            return False
        # A skipped frame cannot raise the alarm: skipping needs an idle ladder and a window with no hit.
        # The start check judges its frame alone (its level was calibrated on single first frames); the
        # debounce window still takes the frame against the alarm threshold.
        if scored:
            debounced = self.debouncer.update(record.score >= alarm_level)
            record.anomaly = debounced or (start_level is not None and record.score >= start_level)
            if record.anomaly:
                record.alarm_source = AlarmSource.START_CHECK if start_level is not None else AlarmSource.DEBOUNCE
        decision = self.ladder.step(ee_pos, record.anomaly)
        record.stage, record.stage_started, record.event = decision.stage, decision.started, decision.event
        if record.alarm_source == AlarmSource.START_CHECK:  # the idle ladder has just started on it
            record.event = f"start check (level {start_level:.3f}): {decision.event}"
        if decision.translation is None:
            self._starting = False  # the policy drives from this step on
        elif self._pause_left is not None:  # the ladder took over; a release waits for the policy to ask again
            self._pause_left = None
            record.release = Release.ENDED_BY_ALARM
            record.event = f"release pause alarm: {record.event}"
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

    def _observe_unscored(self, observation: dict) -> Problem | None:
        """A skipped frame is still checked, and the views the detector keeps a history of are handed to
        it. The rest are only checked, not converted or sent, as a chunked policy's queue pop costs little
        more than that."""
        kept = self.detector.history_keys
        views, problem = detector_views(observation, self.detector, self.config.frame_shape, kept)
        if problem is not None:
            return FailSafe.BAD_OBSERVATION, problem
        if not kept:
            return None
        try:
            self.detector.observe(views)
        except Exception as error:  # a detector that cannot keep its history cannot judge the next frame
            return FailSafe.DETECTOR_ERROR, f"detector raised {type(error).__name__}: {error}"
        return None

    def _score(self, observation: dict, record: StepRecord) -> tuple[float, Problem | None]:
        views, problem = detector_views(observation, self.detector, self.config.frame_shape)
        if problem is not None:
            return math.nan, (FailSafe.BAD_OBSERVATION, problem)
        start = time.perf_counter()
        try:
            by_camera = self.detector.score_views(views)
        except Exception as error:  # any detector failure must stop the arm, not crash or pass through
            return math.nan, (FailSafe.DETECTOR_ERROR, f"detector raised {type(error).__name__}: {error}")
        latency = time.perf_counter() - start
        if not isinstance(by_camera, dict) or not by_camera:
            return math.nan, (FailSafe.DETECTOR_ERROR,
                              f"detector returned {by_camera!r}, not a dict of scores for the views {sorted(views)}")
        camera_scores = {}
        for key, scores in by_camera.items():
            scores = np.asarray(scores, dtype=np.float64).reshape(-1)
            if scores.shape != (1,) or not np.isfinite(scores[0]):
                return math.nan, (FailSafe.DETECTOR_ERROR, f"detector returned {scores.tolist()} for one {key} frame")
            camera_scores[key] = float(scores[0])
        if len(camera_scores) > 1:
            record.camera_scores = camera_scores
        score = max(camera_scores.values())
        if latency > self.config.detector_latency_budget_s:
            return score, (FailSafe.DETECTOR_TOO_SLOW, f"detector took {latency * 1e3:.0f} ms, over the "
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
        if record.fail_safe is not None:
            pass
        elif self._ladder_translation is not None:
            executed[self.layout.translation_action_indices] = self._ladder_translation
            record.decision = Decision.RECOVERY_MOTION
            record.event = record.event or f"{record.stage.name}: recovery motion"
        elif self._pause_left is not None:
            executed = self._release_pause_step(record)
        elif policy_action is None:
            record.hold_still(FailSafe.NO_POLICY_ACTION, "no policy action")
        else:
            raw = policy_action.detach().to("cpu", torch.float32).numpy()
            record.policy_action = raw.reshape(-1).tolist()
            if raw.shape != (1, self.layout.action_dim):
                record.hold_still(FailSafe.BAD_POLICY_ACTION,
                                  f"policy action shape {raw.shape}, expected (1, {self.layout.action_dim})")
            elif not np.all(np.isfinite(raw)):
                record.hold_still(FailSafe.BAD_POLICY_ACTION, "policy emitted a non-finite action")
            else:
                executed = raw[0].copy()
                record.decision = Decision.POLICY_ACTION
                record.gripper_raw = float(raw[0, gripper_index])
                if self.config.gripper.enabled:
                    executed[gripper_index] = self.gripper(record.gripper_raw)
                record.event = record.event or "policy action executed"
                if self._lets_go(float(executed[gripper_index])):
                    executed = self._begin_release(record, executed)
        if record.fail_safe is not None and not record.event:
            record.event = f"{record.fail_safe_detail} -> hold still"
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
        gripper kept closed (the pause follows); else the release itself."""
        steps = round(self.config.release_pause_s * self.layout.fps)
        if steps == 0:
            return executed
        self.gripper.reset(prefill=self._executed_gripper)  # holding still keeps the gripper closed
        executed[self.layout.gripper_action_index] = self._executed_gripper
        self._pause_left = steps
        record.release = Release.PAUSE_BEGAN
        record.event += f"; release pause: hold still for {steps} steps, gripper kept closed"
        return executed

    def _release_pause_step(self, record: StepRecord) -> np.ndarray:
        """A step of the release pause whose frame was judged nominal: hold still, and on its last step
        let go."""
        record.decision = Decision.RELEASE_PAUSE
        self._pause_left -= 1
        if self._pause_left > 0:
            record.release = Release.PAUSING
            record.event = record.event or f"release pause: hold still ({self._pause_left} to go)"
            return self.hold_action()
        self._pause_left = None
        self.gripper.reset(prefill=self.config.gripper.open_value)  # the policy's open votes stand
        record.release = Release.LET_GO
        record.event = record.event or "release pause over, frames nominal: let go"
        return self.hold_action()
