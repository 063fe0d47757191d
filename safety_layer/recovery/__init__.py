"""Recovery after an anomaly: the success model (where to restart from) and the ER1-ER3 ladder."""

from safety_layer.recovery.ladder import LadderDecision, RecoveryConfig, RecoveryLadder, Stage
from safety_layer.recovery.success_model import SuccessModel

__all__ = ["LadderDecision", "RecoveryConfig", "RecoveryLadder", "Stage", "SuccessModel"]
