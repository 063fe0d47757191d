from safety_layer.detector import AnomalyDetector  # noqa: F401
