"""The action envelope: the last thing every executed action passes through (policy, ladder, hold, release
pause), so nothing outside it reaches the robot whatever produced it (docs/decisions/0019-fail-safe-envelope.md).

Three bounds, after LeRobot's `max_relative_target`: a per-step limit on each motion component (for a
relative action the action itself, for an absolute one its distance from the measured value), a box the
commanded end-effector position (or, for joint targets, the joint positions) must stay in, and a gripper
range. A component outside is clamped to the bound and the step records which; a policy action that far
beyond the per-step limit (`refuse_factor`) is not clamped but refused, as a policy that far off is broken
and the direction of its action means nothing.
"""

import math
from dataclasses import dataclass

import numpy as np

from safety_layer.layout import ActionSpace, RobotLayoutConfig


@dataclass
class EnvelopeConfig:
    enabled: bool = True
    # The most each motion component (every action component but the gripper, in action order) may move
    # in one step. None: the translations at layout.max_translation_per_step, the others unbounded.
    max_step: list[float] | None = None
    # The box the commanded EE position stays in (end-effector spaces; for absolute_joint the joint
    # targets, one bound per motion component). None: no box. A component already outside may only move
    # back toward it.
    workspace_low: list[float] | None = None
    workspace_high: list[float] | None = None
    gripper_low: float = 0.0
    gripper_high: float = 1.0
    # A policy action more than this many per-step limits from where it would be allowed is refused (a
    # fail-safe hold), not clamped.
    refuse_factor: float = 10.0


class ActionEnvelope:
    def __init__(self, config: EnvelopeConfig, layout: RobotLayoutConfig):
        self.config, self.layout = config, layout
        self.motion = np.asarray(layout.motion_indices)
        n = len(self.motion)
        if config.max_step is None:
            step = [layout.max_translation_per_step if i in layout.translation_action_indices else math.inf
                    for i in layout.motion_indices]
        else:
            step = config.max_step
        self.max_step = np.asarray(step, dtype=np.float64)
        if self.max_step.shape != (n,) or not np.all(self.max_step > 0):
            raise ValueError(f"envelope.max_step: {config.max_step}; give {n} values > 0, one per action "
                             "component but the gripper, in action order")
        joint = layout.action_space == ActionSpace.ABSOLUTE_JOINT
        # Where the box applies: positions in `self.motion`, and the state indices of their measured values.
        self.box_at = (np.arange(n) if joint else
                       np.asarray([layout.motion_indices.index(i) for i in layout.translation_action_indices]))
        self.box_state = (np.asarray(layout.target_state_indices) if joint
                          else np.asarray(layout.ee_pos_state_indices))
        self.box = None
        if (config.workspace_low is None) != (config.workspace_high is None):
            raise ValueError("envelope.workspace_low/workspace_high: give both or neither")
        if config.workspace_low is not None:
            low, high = np.asarray(config.workspace_low, float), np.asarray(config.workspace_high, float)
            size = len(self.box_at)
            if low.shape != (size,) or high.shape != (size,) or not np.all(low < high):
                raise ValueError(f"envelope.workspace_low/workspace_high: {low.tolist()}..{high.tolist()}; give "
                                 f"{size} values each, every low below its high")
            self.box = (low, high)
        if not (config.gripper_low < config.gripper_high and config.refuse_factor > 1):
            raise ValueError(f"envelope: gripper_low {config.gripper_low} must be below gripper_high "
                             f"{config.gripper_high}, and refuse_factor {config.refuse_factor} above 1")
        self.targets = np.asarray(layout.target_state_indices) if layout.absolute else None

    def _motion(self, action: np.ndarray, state: np.ndarray | None) -> np.ndarray | None:
        """Each motion component's step from the measured value (None if absolute and nothing measured)."""
        values = action[self.motion].astype(np.float64)
        if self.targets is None:
            return values
        return None if state is None else values - state[self.targets]

    def refusal(self, action: np.ndarray, state: np.ndarray | None) -> str | None:
        """Why a policy action is refused rather than clamped, or None."""
        step = self._motion(action, state)
        if step is None:
            return "no measured state to bound an absolute action by"
        far = np.abs(step) > self.config.refuse_factor * self.max_step
        if np.any(far):
            return (f"policy action components {self.motion[far].tolist()} move {np.abs(step[far]).tolist()}, "
                    f"beyond {self.config.refuse_factor:g}x the envelope's per-step limits "
                    f"{self.max_step[far].tolist()}")
        return None

    def apply(self, action: np.ndarray, state: np.ndarray | None) -> tuple[np.ndarray, list[int]]:
        """The action inside the envelope and the indices of the components it clamped. `state`: the
        last measured state (full vector), or None when none was measured this episode."""
        if not self.config.enabled:
            return action, []
        out = action.astype(np.float64)
        step = self._motion(action, state)
        if step is not None:
            bounded = np.clip(step, -self.max_step, self.max_step)
            if self.box is not None and state is not None:
                measured = state[self.box_state]
                low, high = self.box
                target = measured + bounded[self.box_at]
                # Never further out than the measured value: an arm outside may only move back in.
                target = np.clip(target, np.minimum(low, measured), np.maximum(high, measured))
                bounded[self.box_at] = target - measured
            out[self.motion] = bounded if self.targets is None else state[self.targets] + bounded
        g = self.layout.gripper_action_index
        out[g] = min(max(out[g], self.config.gripper_low), self.config.gripper_high)
        out = out.astype(action.dtype)
        clamped = np.flatnonzero(out != action).tolist()
        if not clamped:
            return action, []
        return out, clamped
