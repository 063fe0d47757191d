"""RobotLayoutConfig: where the layer finds the measured pose in observation.state, how actions are laid
out, and which kind of action space they are. It is checked when built, so a bad preset fails before the
first step with the field and the fix, not with an IndexError mid-episode."""

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class ActionSpace(StrEnum):
    """What an action's motion components mean; it decides what "hold still" is
    (docs/decisions/0019-fail-safe-envelope.md)."""

    RELATIVE_EE = "relative_ee"  # end-effector deltas per step: hold = zero motion
    ABSOLUTE_EE = "absolute_ee"  # end-effector pose targets: hold = the last measured pose
    ABSOLUTE_JOINT = "absolute_joint"  # joint position targets: hold = the last measured joint positions


@dataclass
class RobotLayoutConfig:
    """Where the layer finds the EE position in observation.state and how actions are laid out."""

    ee_pos_state_indices: list[int]
    translation_action_indices: list[int]
    gripper_action_index: int
    action_dim: int
    # Per-step bound on each translation component of a recovery motion (the env's own clip, in metres).
    max_translation_per_step: float
    fps: float
    # The box recovery targets (ER2 offsets, ER3 start poses) are clipped to.
    workspace_low: list[float]
    workspace_high: list[float]
    action_space: ActionSpace = ActionSpace.RELATIVE_EE
    # Absolute action spaces only: for each action component but the gripper, in action order, the index
    # in the state of the value it targets (the measured pose or joint position a hold repeats).
    target_state_indices: list[int] | None = None
    # Length of the state vector, to check the indices against at build; None: checked at each step.
    state_dim: int | None = None

    def __post_init__(self):
        self.action_space = ActionSpace(self.action_space)
        check_layout(self)

    @property
    def motion_indices(self) -> list[int]:
        """The action components other than the gripper, in action order."""
        return [i for i in range(self.action_dim) if i != self.gripper_action_index]

    @property
    def absolute(self) -> bool:
        return self.action_space != ActionSpace.RELATIVE_EE


def _fail(field: str, problem: str, fix: str) -> None:
    raise ValueError(f"layout.{field}: {problem}; {fix}")


def _check_indices(field: str, indices: list[int], size: int, of: str) -> None:
    bad = [i for i in indices if not 0 <= i < size]
    if bad:
        _fail(field, f"{bad} out of range for {of}={size}", f"use indices in 0..{size - 1}")
    if len(set(indices)) != len(indices):
        _fail(field, f"{indices} repeats an index", "give each component once")


def check_layout(layout: RobotLayoutConfig) -> None:
    """Raises ValueError naming the field and the fix for the first inconsistency found."""
    if layout.action_dim < 2:
        _fail("action_dim", f"{layout.action_dim}", "an action has at least one motion component and the gripper")
    _check_indices("gripper_action_index", [layout.gripper_action_index], layout.action_dim, "layout.action_dim")
    _check_indices("translation_action_indices", layout.translation_action_indices, layout.action_dim,
                   "layout.action_dim")
    if layout.gripper_action_index in layout.translation_action_indices:
        _fail("translation_action_indices", f"holds the gripper index {layout.gripper_action_index}",
              "list only the x, y, z translation components")
    n = len(layout.ee_pos_state_indices)
    if n == 0 or len(layout.translation_action_indices) != n:
        _fail("ee_pos_state_indices", f"{n} indices for {len(layout.translation_action_indices)} translation "
              "components", "give one state index per translation action component, in the same order")
    if len(set(layout.ee_pos_state_indices)) != n or min(layout.ee_pos_state_indices) < 0:
        _fail("ee_pos_state_indices", f"{layout.ee_pos_state_indices}", "give distinct indices >= 0")
    for name in ("max_translation_per_step", "fps"):
        value = getattr(layout, name)
        if not (math.isfinite(value) and value > 0):
            _fail(name, f"{value}", "it must be a finite number > 0")
    low, high = np.asarray(layout.workspace_low, float), np.asarray(layout.workspace_high, float)
    if low.shape != (n,) or high.shape != (n,):
        _fail("workspace_low/workspace_high", f"lengths {low.size} and {high.size}",
              f"give {n} values each, one per EE position component")
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
        _fail("workspace_low/workspace_high", f"{low.tolist()} .. {high.tolist()}",
              "each low must be finite and below its high")
    targets = layout.target_state_indices
    if layout.absolute and (targets is None or len(targets) != layout.action_dim - 1):
        _fail("target_state_indices", f"{targets} for action_space {layout.action_space.value}",
              f"give {layout.action_dim - 1} state indices, one per action component but the gripper")
    if not layout.absolute and targets is not None:
        _fail("target_state_indices", f"{targets} for action_space relative_ee",
              "leave it unset: a relative hold is zero motion")
    if layout.action_space == ActionSpace.ABSOLUTE_EE:
        expected = [targets[layout.motion_indices.index(i)] for i in layout.translation_action_indices]
        if expected != list(layout.ee_pos_state_indices):
            _fail("target_state_indices", f"the translation components target state {expected}",
                  f"they must be ee_pos_state_indices {layout.ee_pos_state_indices}")
    if layout.state_dim is not None:
        if layout.state_dim < 1:
            _fail("state_dim", f"{layout.state_dim}", "give the state vector's length, or leave it unset")
        _check_indices("ee_pos_state_indices", layout.ee_pos_state_indices, layout.state_dim, "layout.state_dim")
        if targets is not None:
            _check_indices("target_state_indices", targets, layout.state_dim, "layout.state_dim")
    elif targets is not None and min(targets) < 0:
        _fail("target_state_indices", f"{targets}", "give indices >= 0")
