from safety_layer.detector import AnomalyDetector, MultiCameraDetector, load_detector  # noqa: F401
from safety_layer.gripper import GripperMajorityFilter  # noqa: F401
from safety_layer.layer import SafetyLayer, SafetyLayerConfig, SafetyMonitor  # noqa: F401
from safety_layer.recovery import RecoveryLadder, SuccessModel  # noqa: F401
