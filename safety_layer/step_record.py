"""StepRecord: one control step's decision as typed fields, which Rerun logs and the eval metrics count.

`event` is the same decision in words, for a person reading the timeline; nothing parses it.
"""

import math
from dataclasses import dataclass, field
from enum import StrEnum

from safety_layer.recovery.ladder import Stage


class Decision(StrEnum):
    """What drove the executed action."""

    POLICY_ACTION = "policy action"  # the policy's action, its gripper through the filter
    RECOVERY_MOTION = "recovery motion"  # the ladder's (ER1's and a give-up's motion is zero)
    HOLD = "hold"  # a fail-safe: no motion (the action space's hold), the gripper kept at its filtered command
    RELEASE_PAUSE = "release pause"  # a step of a release pause, the policy not run


class AlarmSource(StrEnum):
    """What raised the alarm on a step whose `anomaly` is true."""

    NONE = "none"
    DEBOUNCE = "debounce"  # the N-of-M window over the frames' scores against the threshold
    # The episode's first frame reached the start level (whether or not the window also fired).
    START_CHECK = "start check"


class FailSafe(StrEnum):
    """Why the layer held still instead of acting; `StepRecord.fail_safe_detail` says what it found."""

    BUDGET_SPENT = "episode budget spent"
    BAD_OBSERVATION = "observation cannot be judged"  # a view or the state missing, malformed or NaN
    DETECTOR_ERROR = "detector failed"  # it raised, or returned no usable score
    DETECTOR_TOO_SLOW = "detector over its latency budget"  # no score within the watchdog's budget
    STALE_INPUT = "stale input"  # a camera stalled while the arm moved, or the timestamp did not advance
    NO_POLICY_ACTION = "no policy action"
    BAD_POLICY_ACTION = "policy action unusable"  # wrong type, shape, not finite, or far outside the envelope
    POLICY_ERROR = "policy failed"  # the policy or its processors raised
    POLICY_TOO_SLOW = "policy over its latency budget"  # no action within the watchdog's budget
    LADDER_ERROR = "recovery ladder failed"  # the ladder (or the success model it draws from) raised
    LOGGING_ERROR = "logging failed"  # the Rerun recording of the step raised
    LAYER_ERROR = "safety layer failed"  # anything else in the layer's step raised


class Release(StrEnum):
    """The release pause's part in the step (docs/decisions/0008-release-pause.md)."""

    NONE = "none"
    PAUSE_BEGAN = "pause began"  # the policy first let go: its motion, the gripper kept closed
    PAUSING = "pausing"
    LET_GO = "let go"  # the pause's frames were nominal: the gripper opens
    ENDED_BY_ALARM = "ended by alarm"  # the ladder took over; the gripper stays closed


@dataclass
class StepRecord:
    """One control step: what the layer saw and scored, and what it decided and why."""

    step: int
    sim_time: float
    score: float = math.nan  # the largest member score
    threshold: float = math.nan  # the level the frame was judged against
    camera_scores: dict[str, float] = field(default_factory=dict)  # each member's, when there are several
    anomaly: bool = False
    alarm_source: AlarmSource = AlarmSource.NONE
    stage: Stage = Stage.NONE
    stage_started: bool = False  # the ladder began `stage` on this step
    decision: Decision = Decision.HOLD
    release: Release = Release.NONE
    fail_safe: FailSafe | None = None
    fail_safe_detail: str = ""
    policy_action: list[float] | None = None
    executed_action: list[float] = field(default_factory=list)
    gripper_raw: float = math.nan
    gripper_filtered: float = math.nan
    # Action components the envelope clamped (docs/decisions/0019-fail-safe-envelope.md); empty: none.
    clamped: list[int] = field(default_factory=list)
    stale_cameras: list[str] = field(default_factory=list)  # cameras whose frame repeated while the arm moved
    # Held after giving up until the layer is reset (docs/decisions/0020-hold-until-reset.md).
    awaiting_reset: bool = False
    event: str = ""  # the decision in words, for display
    layer_s: float = 0.0  # the monitor's own compute (scoring, ladder, filter)
    policy_s: float = 0.0
    step_s: float = 0.0  # wall time from observation to decided action, policy included

    def hold_still(self, kind: FailSafe, detail: str) -> None:
        """Marks the step a fail-safe hold."""
        self.fail_safe, self.fail_safe_detail, self.decision = kind, detail, Decision.HOLD
