"""How the ladder's motions reach the robot: the coordinates it moves in, and the action that carries out
one of its bounded steps (docs/decisions/0026-rollout-integration.md).

The ladder works on a position read from the state and returns per-step offsets; what those mean as an
action depends on the robot. `SafetyMonitor` takes one `RecoveryMotion`, chosen by whoever knows what
the layout's `ee_pos_state_indices` name: end-effector coordinates (the default for end-effector
actions) or joints (`JointTargetStep`, which `safety-rollout` injects for joint-target robots).
"""

from abc import ABC, abstractmethod

import numpy as np

from safety_layer.layout import ActionSpace, RobotLayoutConfig


class RecoveryMotion(ABC):
    """`position(state)`: where the ladder sees the arm; `command(hold, step, state)`: the hold action with
    the ladder's step carried out (the envelope bounds it afterwards, as every executed action)."""

    def __init__(self, layout: RobotLayoutConfig):
        self.layout = layout
        self._position_indices = list(layout.ee_pos_state_indices)
        self._action_indices = list(layout.translation_action_indices)

    def position(self, state: np.ndarray) -> np.ndarray:
        return state[self._position_indices]

    @abstractmethod
    def command(self, hold: np.ndarray, step: np.ndarray, state: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def event(self, event: str, stage_name: str) -> str:
        """The step's event text, given the ladder's own (empty on most steps)."""


class TranslateEndEffector(RecoveryMotion):
    """End-effector actions: the step is a translation added to the hold (zero motion for relative actions,
    the measured pose for absolute ones)."""

    def command(self, hold, step, state):
        hold[self._action_indices] += step
        return hold

    def event(self, event, stage_name):
        return event or f"{stage_name}: recovery motion"


class HoldJointTargets(RecoveryMotion):
    """Joint targets with no statement of what the ladder's coordinates are: no EE motion can be commanded,
    so a recovery motion holds still (the arm stays where the alarm found it)."""

    def command(self, hold, step, state):
        return hold

    def event(self, event, stage_name):
        return f"{event or stage_name}; joint targets: recovery motion held still"


class JointTargetStep(RecoveryMotion):
    """Joint targets where `ee_pos_state_indices` name the joints the ladder moves: the target is the
    measured joints plus its bounded step, so ER2 is a joint offset and ER3 a start configuration."""

    def __init__(self, layout: RobotLayoutConfig):
        if layout.action_space != ActionSpace.ABSOLUTE_JOINT:
            raise ValueError(f"JointTargetStep needs layout.action_space=absolute_joint, not {layout.action_space}")
        if len(layout.ee_pos_state_indices) != len(layout.translation_action_indices):
            raise ValueError(f"layout.ee_pos_state_indices {list(layout.ee_pos_state_indices)} must name one joint per "
                             f"layout.translation_action_indices {list(layout.translation_action_indices)} target "
                             "for the ladder to move in joint space")
        super().__init__(layout)

    def command(self, hold, step, state):
        hold[self._action_indices] = state[self._position_indices] + step
        return hold

    def event(self, event, stage_name):
        return event or f"{stage_name}: joint-space recovery motion"


def default_recovery_motion(layout: RobotLayoutConfig) -> RecoveryMotion:
    """End-effector actions translate; joint targets hold unless a caller says the ladder moves joints."""
    if layout.action_space == ActionSpace.ABSOLUTE_JOINT:
        return HoldJointTargets(layout)
    return TranslateEndEffector(layout)
