"""SafetyRolloutConfig: lerobot-rollout's config plus the safety layer's artifacts, preset and operator key."""

from dataclasses import dataclass, field
from pathlib import Path

from lerobot.rollout import RolloutConfig

from safety_layer.evaluation.config import ArtifactPath, DetectorArtifact


@dataclass
class RolloutSafetyArgs:
    # False: LeRobot's rollout exactly, no guard (the "without the layer" condition).
    enabled: bool = True
    # The layer preset: a YAML path or the name of a shipped one; default the shipped
    # <robot.type>_<policy.type>.yaml, else <robot.type>.yaml (bowl_sim, so100_follower).
    preset: str | None = None
    # A detector directory written by safety-train-detector, at a stored operating point or a score.
    detector: DetectorArtifact = field(default_factory=DetectorArtifact)
    # A success_model.json (or its directory) written by safety-fit-success-model, for ER3.
    success_model: ArtifactPath = field(default_factory=ArtifactPath)
    # The key an operator presses to acknowledge a give-up (LeRobot's keyboard listener: a character,
    # or a key name such as "enter"); pressed at any other time it does nothing.
    ack_key: str = "a"
    # Where the JSON-lines event log goes; default the dataset's meta/safety_events.jsonl with a
    # recording strategy, else outputs/safety_rollout/safety_events.jsonl.
    events_path: Path | None = None


@dataclass
class SafetyRolloutConfig(RolloutConfig):
    safety: RolloutSafetyArgs = field(default_factory=RolloutSafetyArgs)
    # Overrides of the preset's fields as draccus arguments; give them as --layer.<field>=VALUE, as
    # with safety-eval (e.g. --layer.recovery.er1_hold_s=2.5).
    layer_overrides: list[str] = field(default_factory=list)
