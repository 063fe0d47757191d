"""SafetyMonitor: the policy-free core of the safety layer, which decides every executed action.

Per step: score the newest frame before acting, debounce the alarm, let the recovery ladder take over the
action stream while an anomaly persists, and pass the policy's gripper command through the majority
filter. Whenever a frame cannot be judged (missing, malformed, NaN, stale, detector failure, too slow),
the policy emits an unusable action, or any part of the step raises, it holds still: fail safe, never
fail open. Every executed action then passes through the action envelope. It owns no policy, so the
same object backs `SafetyLayer` and the LeRobot processor steps in `safety_layer.processor`.
"""

import math
import time
from collections.abc import Callable

import numpy as np
import torch

from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.envelope import ActionEnvelope
from safety_layer.gripper import GripperMajorityFilter
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.layout import check_layout
from safety_layer.observation_checks import detector_views, read_state
from safety_layer.recovery.ladder import RecoveryLadder, Stage
from safety_layer.recovery.motion import RecoveryMotion, default_recovery_motion
from safety_layer.recovery.success_model import SuccessModel
from safety_layer.stale_frames import StaleInputCheck
from safety_layer.step_record import AlarmSource, Decision, FailSafe, Release, StepRecord
from safety_layer.watchdog import Watchdog

# A reason to hold still: its kind and what was found.
Problem = tuple[FailSafe, str]


class NoSafeHoldError(RuntimeError):
    """An absolute action space with no state measured yet this episode: there is no target that holds the
    arm where it is, so the robot loop must send nothing (the arm keeps its last command)."""


def _raised(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}"


class SafetyMonitor:
    """`observe(obs)` before the policy acts, then `decide(policy_action)`; `records` holds the episode's steps."""

    def __init__(
        self,
        config: SafetyLayerConfig,
        detector: AnomalyScorer | None = None,
        success_model: SuccessModel | None = None,
        on_policy_reset: Callable[[], None] | None = None,
        recovery_motion: RecoveryMotion | None = None,
    ):
        """`recovery_motion`: how the ladder's motions become actions (`safety_layer.recovery.motion`;
        default: by the layout's action space)."""
        if config.detection and detector is None:
            raise ValueError("safety detection is on but no detector was given: pass --detector.path=DIR "
                             "or run with --safety=false")
        check_layout(config.layout)  # again: a config changed in code after it was built
        self.config, self.detector = config, detector
        self.layout = config.layout
        self.on_policy_reset = on_policy_reset
        self.recovery_motion = recovery_motion or default_recovery_motion(config.layout)
        self.gripper = GripperMajorityFilter.from_config(config.gripper)
        self.envelope = ActionEnvelope(config.envelope, config.layout)
        self.ladder = (RecoveryLadder(config.recovery, config.layout, success_model)
                       if config.detection else None)
        self.debouncer = detector.make_debouncer() if config.detection else None
        self.stale = StaleInputCheck(config.stale_input, tuple(detector.camera_keys)) if config.detection else None
        self.detector_watchdog = Watchdog("safety-detector")
        self.detector_budget_s = config.detector_budget_periods / config.layout.fps
        # The state indices a step reads: the EE position, and an absolute space's targets.
        self._needed = list(self.layout.ee_pos_state_indices) + list(self.layout.target_state_indices or [])
        self._measured: np.ndarray | None = None  # the last state measured this episode (float64)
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
            self.stale.reset()
            # On the detector's worker: after a call still running there, before the next one.
            self.detector_watchdog.submit(self.detector.reset)
        self._measured = None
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
        """Judges the newest observation; returns whether the policy should produce this step's action.
        Never raises: whatever goes wrong is a fail-safe hold with its reason."""
        start = time.perf_counter()
        step = len(self.records)
        record = StepRecord(step=step, sim_time=step / self.layout.fps)
        self._pending, self._ladder_translation = record, None
        try:
            problem = self._judge(observation, record)
        except Exception as error:  # nothing escapes the control loop
            problem = FailSafe.LAYER_ERROR, f"judging the observation raised {_raised(error)}"
        if problem is not None:
            record.hold_still(*problem)
            if self.ladder is not None:
                record.stage = self.ladder.stage
            record.event = (f"{record.fail_safe_detail} -> hold still" if problem[0] == FailSafe.BUDGET_SPENT
                            else f"cannot judge: {record.fail_safe_detail} -> hold still")
        record.layer_s = time.perf_counter() - start
        return problem is None and self._ladder_translation is None and not self.release_pausing

    def _judge(self, observation: dict, record: StepRecord) -> Problem | None:
        if self.budget_spent:
            return FailSafe.BUDGET_SPENT, f"episode budget h_max={self.config.max_episode_steps} spent"
        if not isinstance(observation, dict):
            return FailSafe.BAD_OBSERVATION, f"the observation is a {type(observation).__name__}, not a dict"
        state, bad_state = read_state(observation, self.config.state_key, self._needed, self.layout.state_dim)
        if bad_state is not None:
            return FailSafe.BAD_OBSERVATION, bad_state
        self._measured = state
        if self.ladder is None:
            return None
        ee_pos = self.recovery_motion.position(state)
        # The level this frame is judged against (logged as the threshold, so the timeline shows why the
        # layer acted): the start level while nothing has moved yet, else the alarm threshold.
        alarm_level = float(self.detector.threshold)
        start_level = self.start_level if self._starting and self.ladder.stage == Stage.NONE else None
        record.threshold = alarm_level if start_level is None else start_level
        scored = self.scores_frame()
        if scored:
            record.score, problem = self._score(observation, record)
        else:
            problem = self._observe_unscored(observation)
        if problem is not None:
            return problem
        record.stale_cameras, stale = self.stale.check(observation, ee_pos)
        # A skipped frame cannot raise the alarm: skipping needs an idle ladder and a window with no hit.
        # The start check judges its frame alone (its level was calibrated on single first frames); the
        # debounce window still takes the frame against the alarm threshold.
        if scored:
            debounced = self.debouncer.update(record.score >= alarm_level)
            record.anomaly = debounced or (start_level is not None and record.score >= start_level)
            if record.anomaly:
                record.alarm_source = AlarmSource.START_CHECK if start_level is not None else AlarmSource.DEBOUNCE
        try:
            decision = self.ladder.step(ee_pos, record.anomaly)
        except Exception as error:  # e.g. the success model: hold, and let the ladder try again next step
            return FailSafe.LADDER_ERROR, f"the recovery ladder raised {_raised(error)}"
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
        if decision.translation is None and stale is not None:
            # Stale input stops the policy driving blind; the ladder's motions go by the state, and its
            # stages are still judged on the scores (a stalled frame keeps or clears the alarm as it is).
            return FailSafe.STALE_INPUT, stale
        return None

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
        return self._call_detector(self.detector.observe, views)[1]

    def _call_detector(self, method, views: dict) -> tuple[object, Problem | None]:
        """`method(views)` on the detector's watchdog; (its result, None) or (None, why to hold)."""
        outcome = self.detector_watchdog.call(self.detector_budget_s, method, views)
        if outcome.late:
            behind = "; still on an earlier frame" if outcome.queued_behind else ""
            return None, (FailSafe.DETECTOR_TOO_SLOW,
                          f"detector gave no answer within {outcome.seconds * 1e3:.0f} ms: over the "
                          f"{self.detector_budget_s * 1e3:.0f} ms budget ({self.config.detector_budget_periods:g} "
                          f"control periods){behind}")
        if outcome.error is not None:  # any detector failure must stop the arm, not crash or pass through
            return None, (FailSafe.DETECTOR_ERROR, f"detector raised {_raised(outcome.error)}")
        return outcome.value, None

    def _score(self, observation: dict, record: StepRecord) -> tuple[float, Problem | None]:
        views, problem = detector_views(observation, self.detector, self.config.frame_shape)
        if problem is not None:
            return math.nan, (FailSafe.BAD_OBSERVATION, problem)
        by_camera, problem = self._call_detector(self.detector.score_views, views)
        if problem is not None:
            return math.nan, problem
        if not isinstance(by_camera, dict) or not by_camera:
            return math.nan, (FailSafe.DETECTOR_ERROR,
                              f"detector returned {by_camera!r}, not a dict of scores for the views {sorted(views)}")
        camera_scores = {}
        for key, scores in by_camera.items():
            try:
                scores = np.asarray(scores, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError) as error:
                return math.nan, (FailSafe.DETECTOR_ERROR, f"detector returned {scores!r} for {key} ({error})")
            if scores.shape != (1,) or not np.isfinite(scores[0]):
                return math.nan, (FailSafe.DETECTOR_ERROR, f"detector returned {scores.tolist()} for one {key} frame")
            camera_scores[str(key)] = float(scores[0])
        if len(camera_scores) > 1:
            record.camera_scores = camera_scores
        return max(camera_scores.values()), None

    # ---- action side ------------------------------------------------------------------------
    def hold_action(self) -> np.ndarray:
        """No motion, the gripper kept at its filtered command: zero for relative actions, the last
        measured pose or joint positions for absolute ones."""
        action = np.zeros(self.layout.action_dim, dtype=np.float32)
        if self.layout.absolute:
            if self._measured is None:
                raise NoSafeHoldError(f"action_space {self.layout.action_space.value}: no valid "
                                      f"{self.config.state_key} measured since reset, so no target holds the arm; "
                                      "send no action this step")
            action[self.layout.motion_indices] = self._measured[self.layout.target_state_indices]
        action[self.layout.gripper_action_index] = self.gripper.current
        return action

    def decide(self, policy_action: torch.Tensor | None, policy_s: float = 0.0,
               failure: Problem | None = None) -> torch.Tensor:
        """Returns the (1, A) action to execute, inside the envelope, and records the step's decision.
        `failure`: why there is no policy action (the policy raised or was too slow), if the step needed one."""
        start = time.perf_counter()
        record = self._pending
        if record is None:  # misuse, but the arm must still get a safe action
            record = StepRecord(step=len(self.records), sim_time=len(self.records) / self.layout.fps)
            record.hold_still(FailSafe.LAYER_ERROR, "decide() called without observe() for this step")
        self._pending = None
        record.policy_s = policy_s
        is_tensor = isinstance(policy_action, torch.Tensor)
        if policy_action is not None:
            self.policy_steps += 1
        try:
            executed = self._decide(record, policy_action, failure)
        except NoSafeHoldError:
            raise
        except Exception as error:  # nothing escapes the control loop
            record.hold_still(FailSafe.LAYER_ERROR, f"deciding the action raised {_raised(error)}")
            executed = self.hold_action()
        if record.fail_safe is not None and not record.event:
            record.event = f"{record.fail_safe_detail} -> hold still"
        executed, record.clamped = self.envelope.apply(executed, self._measured)
        if record.clamped:
            record.event += f"; envelope clamped components {record.clamped}"
        gripper_index = self.layout.gripper_action_index
        record.gripper_filtered = self._executed_gripper = float(executed[gripper_index])
        record.executed_action = executed.tolist()
        record.awaiting_reset = (self.ladder is not None and self.ladder.stage == Stage.GIVE_UP
                                 and not self.config.recovery.resume_after_give_up)
        record.layer_s += time.perf_counter() - start
        self.records.append(record)
        out = torch.from_numpy(executed)[None]
        return out.to(policy_action.device) if is_tensor else out

    def hold_instead(self, kind: FailSafe, detail: str) -> torch.Tensor:
        """Turns the current step (or, once decided, the last one) into a fail-safe hold and returns its
        action: for a failure found outside `observe`/`decide` (the policy wrapper, the Rerun log)."""
        if self._pending is None:
            self._pending = self.records.pop() if self.records else StepRecord(
                step=0, sim_time=0.0)
            self._pending.clamped = []
        self._pending.hold_still(kind, detail)
        self._pending.event = ""
        return self.decide(None)

    def _decide(self, record: StepRecord, policy_action, failure: Problem | None) -> np.ndarray:
        executed = self.hold_action()
        gripper_index = self.layout.gripper_action_index
        if record.fail_safe is not None:
            pass
        elif self._ladder_translation is not None:
            record.decision = Decision.RECOVERY_MOTION
            executed = self.recovery_motion.command(executed, self._ladder_translation, self._measured)
            record.event = self.recovery_motion.event(record.event, record.stage.name)
        elif self._pause_left is not None:
            executed = self._release_pause_step(record)
        elif policy_action is None:
            record.hold_still(*(failure or (FailSafe.NO_POLICY_ACTION, "no policy action")))
        elif not isinstance(policy_action, torch.Tensor):
            record.hold_still(FailSafe.BAD_POLICY_ACTION,
                              f"policy action is a {type(policy_action).__name__}, not a torch.Tensor")
        else:
            raw = policy_action.detach().to("cpu", torch.float32).numpy()
            record.policy_action = raw.reshape(-1)[:4 * self.layout.action_dim].tolist()
            refusal = None
            if not policy_action.is_floating_point():  # an integer action is a bug upstream, not a command
                refusal = f"policy action dtype {policy_action.dtype}, expected floating point"
            elif raw.shape != (1, self.layout.action_dim):
                refusal = f"policy action shape {raw.shape}, expected (1, {self.layout.action_dim})"
            elif not np.all(np.isfinite(raw)):
                refusal = "policy emitted a non-finite action"
            elif self.config.envelope.enabled:
                refusal = self.envelope.refusal(raw[0], self._measured)
            if refusal is not None:
                record.hold_still(FailSafe.BAD_POLICY_ACTION, refusal)
                return executed
            executed = raw[0].copy()
            record.decision = Decision.POLICY_ACTION
            record.gripper_raw = float(raw[0, gripper_index])
            if self.config.gripper.enabled:
                executed[gripper_index] = self.gripper(record.gripper_raw)
            record.event = record.event or "policy action executed"
            if self._lets_go(float(executed[gripper_index])):
                executed = self._begin_release(record, executed)
        return executed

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
