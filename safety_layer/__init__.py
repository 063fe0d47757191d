"""Safety layer for learned robot policies: anomaly detector, gripper filter, recovery ladder.

The public names load on first use (PEP 562), so a process that needs one part, such as the detector
worker, does not import them all.
"""

import importlib

_PUBLIC = {
    "AnomalyDetector": "safety_layer.detector",
    "MultiCameraDetector": "safety_layer.detector",
    "load_detector": "safety_layer.detector",
    "GripperMajorityFilter": "safety_layer.gripper",
    "SafetyLayer": "safety_layer.layer",
    "SafetyLayerConfig": "safety_layer.layer_config",
    "SafetyMonitor": "safety_layer.monitor",
    "StepRecord": "safety_layer.step_record",
    "resolve_preset": "safety_layer.evaluation.preset",
    "RecoveryLadder": "safety_layer.recovery",
    "SuccessModel": "safety_layer.recovery",
}
__all__ = list(_PUBLIC)


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'safety_layer' has no attribute {name!r}")
    return getattr(importlib.import_module(_PUBLIC[name]), name)
