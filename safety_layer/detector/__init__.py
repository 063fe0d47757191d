"""Visual anomaly detector: DINO-fine-tuned ResNet features, a nominal memory bank, calibrated thresholds."""

from safety_layer.detector.debounce import NofMDebounce
from safety_layer.detector.detector import AnomalyDetector
from safety_layer.detector.multi import MultiCameraDetector, load_detector
from safety_layer.detector.scorer import AnomalyScorer

__all__ = ["AnomalyDetector", "AnomalyScorer", "MultiCameraDetector", "NofMDebounce", "load_detector"]
