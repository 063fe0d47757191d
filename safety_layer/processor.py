"""The safety layer as LeRobot processor steps, the form LeRobot 0.6 pipelines take per-step features in.

- `GripperFilterProcessorStep`: the majority filter alone, for any action pipeline.
- `SafetyObservationProcessorStep` + `SafetyActionProcessorStep`: a stateful pair sharing one
  `SafetyMonitor`. Put the observation step in the env preprocessor (it sees the unnormalized
  observation and judges the frame) and the action step in the env postprocessor (it replaces the
  unnormalized policy action with the monitor's decision). LeRobot has no observation channel into
  the postprocessor, hence the shared monitor. In this form the policy is always queried; its
  action is simply overridden while the ladder or the fail-safe holds the arm, and ER3's policy reset
  reaches the policy through `SafetyMonitor.on_policy_reset`.

These steps hold live objects (detector, monitor), so they are built in code with
`make_safety_processor_steps`, not restored from a saved pipeline JSON.
"""

from dataclasses import asdict, dataclass, field

import torch
from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.processor import ActionProcessorStep, ObservationProcessorStep

from safety_layer.gripper import GripperFilterConfig, GripperMajorityFilter
from safety_layer.monitor import SafetyMonitor


@dataclass
class GripperFilterProcessorStep(ActionProcessorStep):
    """Filters column `gripper_index` of a (B, A) action tensor, one filter per batch row."""

    gripper_index: int = -1
    config: GripperFilterConfig = field(default_factory=GripperFilterConfig)

    def __post_init__(self):
        if isinstance(self.config, dict):  # restored from a saved pipeline's JSON
            self.config = GripperFilterConfig(**self.config)
        self._filters: list[GripperMajorityFilter] = []

    def action(self, action: torch.Tensor) -> torch.Tensor:
        if action.ndim != 2:
            raise ValueError(f"GripperFilterProcessorStep expects a (B, A) action, got shape {tuple(action.shape)}")
        if len(self._filters) != action.shape[0]:
            self._filters = [GripperMajorityFilter.from_config(self.config) for _ in range(action.shape[0])]
        filtered = action.clone()
        for row, gripper in enumerate(self._filters):
            filtered[row, self.gripper_index] = gripper(float(action[row, self.gripper_index]))
        return filtered

    def reset(self) -> None:
        self._filters = []

    def get_config(self) -> dict:
        return {"gripper_index": self.gripper_index, "config": asdict(self.config)}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


class SafetyObservationProcessorStep(ObservationProcessorStep):
    """Judges each observation with the shared monitor; passes the observation through unchanged."""

    def __init__(self, monitor: SafetyMonitor):
        self.monitor = monitor

    def observation(self, observation: dict) -> dict:
        self.monitor.observe(observation)
        return observation

    def reset(self) -> None:
        self.monitor.reset()

    def transform_features(self, features):
        return features


class SafetyActionProcessorStep(ActionProcessorStep):
    """Replaces the policy's action with the monitor's decision for the observation just judged."""

    def __init__(self, monitor: SafetyMonitor):
        self.monitor = monitor

    def action(self, action: torch.Tensor) -> torch.Tensor:
        decided = self.monitor.decide(action)  # never raises on a bad action: it holds still
        return decided.to(action.dtype) if isinstance(action, torch.Tensor) and action.is_floating_point() else decided

    def transform_features(self, features):
        return features


def make_safety_processor_steps(
    monitor: SafetyMonitor,
) -> tuple[SafetyObservationProcessorStep, SafetyActionProcessorStep]:
    """The (env preprocessor step, env postprocessor step) pair sharing `monitor`."""
    return SafetyObservationProcessorStep(monitor), SafetyActionProcessorStep(monitor)
