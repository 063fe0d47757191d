"""The per-frame anomaly labels a LeRobot dataset carries for the detector: one definition, which the
recorders that write them and the detector's training that reads them both import."""

# bool (1,) per frame: an injected anomaly is active at this frame.
ANOMALY_KEY = "safety.anomaly"
# int64 (1,) per frame: 0 = none, else 1 + an index into the dataset's list of anomaly type names.
ANOMALY_TYPE_KEY = "safety.anomaly_type"
# That list, as a JSON array of names, beside the dataset's other metadata.
ANOMALY_TYPES_FILE = "meta/bowl_anomaly_types.json"
