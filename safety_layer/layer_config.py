"""SafetyLayerConfig: what the safety layer needs to know about the robot and how it decides."""

from dataclasses import dataclass, field

from safety_layer.envelope import ActionEnvelope, EnvelopeConfig
from safety_layer.gripper import GripperFilterConfig
from safety_layer.layout import RobotLayoutConfig
from safety_layer.recovery.ladder import RecoveryConfig
from safety_layer.stale_frames import StaleInputConfig


@dataclass
class SafetyLayerConfig:
    layout: RobotLayoutConfig
    gripper: GripperFilterConfig = field(default_factory=GripperFilterConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    # Bounds every executed action (docs/decisions/0019-fail-safe-envelope.md).
    envelope: EnvelopeConfig = field(default_factory=EnvelopeConfig)
    # Stalled cameras and non-advancing timestamps hold the arm (docs/decisions/0019-fail-safe-envelope.md).
    stale_input: StaleInputConfig = field(default_factory=StaleInputConfig)
    # False: no detector and no ladder (the "without the layer" condition); the gripper filter and the
    # NaN-action fail-safe stay, as they are part of executing the policy in the paper.
    detection: bool = True
    state_key: str = "observation.state"
    # (H, W, 3) the detector was trained on; frames of another shape are not judged. None: any shape.
    frame_shape: list[int] | None = None
    # Watchdog budgets, in control periods (1 / layout.fps): a detector score or a policy action that has
    # not arrived by then cannot gate or be the current action, so the step holds still while the call
    # goes on on its worker thread (docs/decisions/0019-fail-safe-envelope.md). The policy's first call
    # after the layer is built waits without a bound (models load lazily: tokenizers, CUDA kernels).
    # policy_budget_periods None: the policy runs unbounded on the control thread.
    detector_budget_periods: float = 5.0
    policy_budget_periods: float | None = 5.0
    # h_max: control steps per episode, recovery steps included (Alg. 2); None leaves it to the env.
    max_episode_steps: int | None = None
    # Score the frame while the policy computes its action for the same frame, on another thread (torch
    # releases the GIL), so the layer adds little latency. The action is still only executed once its
    # frame is judged nominal; while the ladder is recovering the policy is not run at all.
    concurrent_detection: bool = True
    # Score every n-th frame while the ladder is idle and the debounce window holds no hit, every frame
    # otherwise (docs/decisions/0006-detection-stride.md). A chunked policy (ACT) spends most steps
    # popping its queue, so scoring each frame costs more than the policy; n > 1 trades up to n - 1
    # frames of detection delay for that cost. The n-th frames are counted in the policy's own steps
    # since its last reset (not in episode steps, which also count holds and recoveries), so with n
    # equal to a chunked policy's n_action_steps every scored idle frame is one the policy plans its
    # next chunk on, and the scoring overlaps with that planning. Skipped frames are still checked
    # (present, right shape, finite), so a camera that stops still stops the arm, and the policy runs
    # inline on them: there is no scoring to overlap with. A release pause scores every frame.
    detection_stride: int = 1
    # Start check (docs/decisions/0007-start-check.md): an episode's first frame (before anything has
    # moved) also raises the alarm on its own when it reaches the detector's `start_threshold`,
    # calibrated on held-out nominal episodes' first frames. A robot standing at its start pose sees far
    # less nominal variation than one in motion, so the all-frames level is lax there: a bowl turned
    # over before the episode began scored under it. The ladder then judges its stages against the
    # all-frames threshold as for any alarm: the start level cannot clear on a layout that is merely
    # unusual, which no recovery changes. No effect with a detector that stores no start level.
    start_check: bool = True
    # Release pause, s (docs/decisions/0008-release-pause.md): when the (filtered) gripper command first
    # says open, keep that step's motion with the gripper closed, then hold still this long while the
    # detector goes on judging frames, and let go there. An anomaly that begins during the approach (a
    # bowl starting to slide) often reaches the alarm a step or two after the policy decides to let go,
    # which cannot be undone; the pause lets that alarm come first. The policy is not run during the
    # pause. 0: let go at once.
    release_pause_s: float = 0.0

    def __post_init__(self):
        if not self.release_pause_s >= 0.0:
            raise ValueError(f"release_pause_s must be >= 0 (0 lets go at once), got {self.release_pause_s}")
        ActionEnvelope(self.envelope, self.layout)  # raises, naming the envelope field, if it does not fit
        for name in ("detector_budget_periods", "policy_budget_periods"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"{name} must be > 0 control periods, got {value}")
        if self.detection_stride < 1:
            raise ValueError(f"detection_stride must be >= 1 (1 scores every frame), got {self.detection_stride}")
