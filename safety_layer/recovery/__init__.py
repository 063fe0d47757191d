"""Recovery after an anomaly: the success model (where to restart from), the ER1-ER3 ladder, and how its
motions become actions."""

from safety_layer.recovery.ladder import LadderDecision, RecoveryConfig, RecoveryLadder, Stage
from safety_layer.recovery.motion import JointTargetStep, RecoveryMotion, TranslateEndEffector
from safety_layer.recovery.success_model import SuccessModel

__all__ = ["JointTargetStep", "LadderDecision", "RecoveryConfig", "RecoveryLadder", "RecoveryMotion", "Stage",
           "SuccessModel", "TranslateEndEffector"]
