"""The recovery ladder of Alg. 2: ER1 hold still, ER2 perturb, ER3 restart from a success-model pose.

It fixes what the authors' ladder got wrong (docs/decisions/0009-recovery-ladder.md): every recovery
step is a control step that counts against the episode budget, ER2 is a Gaussian offset in a random
signed direction, targets are clipped to the workspace, stages escalate while the anomaly persists, and
ER3 resets are capped, after which the layer gives up and holds still until it is reset
(`resume_after_give_up=True` hands back once the alarm has been clear for `settle_s` instead). Motions
are relative end-effector translations computed from the observed state and bounded per step, so no
simulator internals are needed and a real arm is driven the same way.

Each stage runs to completion (ER1's pause, or a move plus `settle_s` of stillness) and is then
judged on the debounced alarm: clear -> hand control back (the policy is reset, as its queued plan
predates the interruption); still anomalous -> the next stage. ER2's offset is drawn from
N(0, sigma_d^2 I), i.e. a random signed direction with a Gaussian magnitude.
"""

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from safety_layer.layout import RobotLayoutConfig
from safety_layer.recovery.success_model import SuccessModel


@dataclass
class RecoveryConfig:
    er1_hold_s: float = 4.5
    er2_sigma_d: float = 0.02
    # After a move, hold this long so the detector judges the new view over a few frames.
    settle_s: float = 0.5
    # A move ends when every axis is within this distance of its target, or after move_timeout_s.
    position_tolerance: float = 0.005
    move_timeout_s: float = 3.0
    # ER3 restarts per episode; when they are spent and the anomaly persists the layer gives up.
    max_resets: int = 2
    # After giving up, hold still until the layer is reset (`SafetyLayer.reset()`: a new episode, or an
    # operator's acknowledgement on a robot), as a protective stop asks for a deliberate reset
    # (docs/decisions/0020-hold-until-reset.md). True (an explicit opt-in): hand back to the policy once
    # the alarm has been clear for settle_s, so an anomaly that outlasts the ladder is not the end of
    # the episode (docs/decisions/0009-recovery-ladder.md).
    resume_after_give_up: bool = False
    # When ER1 or ER2 clears the anomaly, first move to a start pose drawn from the success model (as ER3
    # does), then hand back with the policy reset. For policies that resume poorly from where they were
    # stopped: octo succeeded in 14 of 33 paper-suite episodes handed back in place after ER1/ER2, and
    # in 61 of 72 that went through an ER3 reset (ACT: 39/46 and 87/93); with this on, octo's success
    # under the paper suite rose from 67 % to 73 % (docs/decisions/0009-recovery-ladder.md). An alarm at
    # the start pose escalates as if the stage had not cleared. Needs a success model.
    hand_back_from_start: bool = False
    seed: int = 0


class Stage(IntEnum):
    NONE = 0
    ER1 = 1
    ER2 = 2
    ER3 = 3
    GIVE_UP = 4


# The stages that count attempts (everything but NONE), in escalation order.
RECOVERY_STAGES = (Stage.ER1, Stage.ER2, Stage.ER3, Stage.GIVE_UP)


@dataclass
class LadderDecision:
    """What the ladder wants this step. `translation is None` means the policy drives; `started`: `stage`
    began on this step (an attempt of it is counted); `event`: the decision in words, for display."""

    stage: Stage
    translation: np.ndarray | None
    event: str = ""
    reset_policy: bool = False
    started: bool = False


class RecoveryLadder:
    """Per-step state machine; feed it the current EE position and the debounced alarm every step."""

    def __init__(self, config: RecoveryConfig, layout: RobotLayoutConfig, success_model: SuccessModel | None):
        if config.max_resets > 0 and success_model is None:
            raise ValueError(
                "ER3 needs a success model: pass --success_model.path=DIR (fit one with "
                "`safety-fit-success-model`) or set recovery.max_resets=0 to disable ER3"
            )
        if config.hand_back_from_start and success_model is None:
            raise ValueError("recovery.hand_back_from_start needs a success model to draw start poses from: pass "
                             "--success_model.path=DIR or set recovery.hand_back_from_start=false")
        if success_model is not None:
            success_model.check_fits(layout.ee_pos_state_indices, layout.workspace_low, layout.workspace_high)
        self.config, self.layout, self.success_model = config, layout, success_model
        self.workspace_low = np.asarray(layout.workspace_low, dtype=np.float64)
        self.workspace_high = np.asarray(layout.workspace_high, dtype=np.float64)
        self.rng = np.random.default_rng(config.seed)
        # Per stage, across episodes; GIVE_UP's attempts are give-ups and its clears hand-backs after one.
        self.attempts = {s: 0 for s in RECOVERY_STAGES}
        self.cleared = {s: 0 for s in RECOVERY_STAGES}
        self.reset()

    def reset(self, episode_seed: int | None = None) -> None:
        """New episode: no stage active, ER3 budget restored. Counters persist across episodes.

        With `episode_seed`, the episode's ER2 offsets and ER3 targets depend only on `config.seed` and
        it, so an episode replays the same whatever ran before it; without, the draws go on from the last
        episode's.
        """
        if episode_seed is not None:
            self.rng = np.random.default_rng([self.config.seed, episode_seed])
        self.stage = Stage.NONE
        self.resets_used = 0
        self._target: np.ndarray | None = None
        self._move_steps_left = 0
        self._hold_steps_left = 0
        self._returning = False  # the stage cleared; moving to a start pose before handing back

    @property
    def active(self) -> bool:
        return self.stage != Stage.NONE

    def _steps(self, seconds: float) -> int:
        return max(1, round(seconds * self.layout.fps))

    def _start(self, stage: Stage, ee_pos: np.ndarray) -> str:
        # ER3's target first: a success model that raises leaves the ladder as it was, to try again.
        target = self._start_pose() if stage == Stage.ER3 else None
        self.stage, self._returning = stage, False
        self.attempts[stage] += 1
        if stage == Stage.GIVE_UP:
            self._target, self._move_steps_left = None, 0
            self._hold_steps_left = self._steps(self.config.settle_s)
            return f"GIVE_UP: anomaly persists after {self.resets_used} ER3 resets; holding still"
        if stage == Stage.ER1:
            self._target, self._move_steps_left = None, 0
            self._hold_steps_left = self._steps(self.config.er1_hold_s)
            return f"ER1: hold still for {self._hold_steps_left} steps"
        if stage == Stage.ER2:
            offset = self.rng.normal(0.0, self.config.er2_sigma_d, size=len(ee_pos))
            target = np.clip(ee_pos + offset, self.workspace_low, self.workspace_high)
            detail = f"offset {np.round(target - ee_pos, 4).tolist()} m"
        else:
            self.resets_used += 1
            self._move_to(target)
            return f"ER3: move reset {self.resets_used}/{self.config.max_resets} to {np.round(target, 3).tolist()}"
        self._move_to(target)
        return f"{stage.name}: move {detail}"

    def _move_to(self, target: np.ndarray) -> None:
        self._target = target
        self._move_steps_left = self._steps(self.config.move_timeout_s)
        self._hold_steps_left = self._steps(self.config.settle_s)

    def _start_pose(self) -> np.ndarray:
        return self.success_model.sample(1, self.rng, self.workspace_low, self.workspace_high)[0]

    def _motion(self, ee_pos: np.ndarray) -> np.ndarray:
        """One bounded relative step toward the target, or zero once it is reached or timed out."""
        zero = np.zeros_like(ee_pos)
        if self._target is None or self._move_steps_left == 0:
            return zero
        error = self._target - ee_pos
        if np.all(np.abs(error) <= self.config.position_tolerance):
            self._move_steps_left = 0
            return zero
        self._move_steps_left -= 1
        bound = self.layout.max_translation_per_step
        return np.clip(error, -bound, bound)

    def step(self, ee_pos: np.ndarray, alarm: bool) -> LadderDecision:
        ee_pos = np.asarray(ee_pos, dtype=np.float64)
        if self.stage == Stage.GIVE_UP:
            return self._given_up(ee_pos, alarm)
        if self.stage == Stage.NONE:
            if not alarm:
                return LadderDecision(Stage.NONE, None)
            event = "anomaly -> " + self._start(Stage.ER1, ee_pos)
            return LadderDecision(self.stage, self._motion(ee_pos), event, started=True)

        motion = self._motion(ee_pos)
        if self._move_steps_left > 0:
            return LadderDecision(self.stage, motion)
        if self._hold_steps_left > 0:
            self._hold_steps_left -= 1
            return LadderDecision(self.stage, np.zeros_like(ee_pos))
        # The stage has finished: judge it on the current alarm.
        finished = self.stage
        reset_policy = finished == Stage.ER3
        if not alarm and self.config.hand_back_from_start and finished != Stage.ER3 and not self._returning:
            target = self._start_pose()
            self._returning = True
            self._move_to(target)
            return LadderDecision(self.stage, self._motion(ee_pos),
                                  f"{finished.name} cleared the anomaly: move to start pose "
                                  f"{np.round(target, 3).tolist()} before handing back")
        if not alarm:
            self.cleared[finished] += 1
            self.stage = Stage.NONE
            return LadderDecision(Stage.NONE, None, f"{finished.name} cleared the anomaly: hand back to policy",
                                  reset_policy=True)
        event = f"{finished.name} did not clear the anomaly -> " + self._start(self._next_stage(finished), ee_pos)
        return LadderDecision(self.stage, self._motion(ee_pos), event, reset_policy=reset_policy, started=True)

    def _next_stage(self, stage: Stage) -> Stage:
        """The stage to try after `stage` did not clear the anomaly."""
        if stage == Stage.ER1:
            return Stage.ER2
        # ER2, ER3 or a give-up; the reset budget is per episode, so it may be spent by an earlier anomaly
        return Stage.ER3 if self.resets_used < self.config.max_resets else Stage.GIVE_UP

    def _given_up(self, ee_pos: np.ndarray, alarm: bool) -> LadderDecision:
        """Holds still; hands back once the alarm has been clear for settle_s (if configured to)."""
        hold = LadderDecision(Stage.GIVE_UP, np.zeros_like(ee_pos))
        if alarm or not self.config.resume_after_give_up:
            self._hold_steps_left = self._steps(self.config.settle_s)
            return hold
        if self._hold_steps_left > 0:
            self._hold_steps_left -= 1
            return hold
        self.cleared[Stage.GIVE_UP] += 1
        self.stage = Stage.NONE
        return LadderDecision(Stage.NONE, None, "the anomaly cleared after giving up: hand back to policy",
                              reset_policy=True)
