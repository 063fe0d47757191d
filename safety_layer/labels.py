"""The per-frame anomaly labels a LeRobot dataset carries for the detector: one definition, which the
recorders that write them and the detector's training that reads them both import."""

# bool (1,) per frame: an injected anomaly is active at this frame.
ANOMALY_KEY = "safety.anomaly"
# int64 (1,) per frame: 0 = none, else 1 + an index into the dataset's list of anomaly type names.
ANOMALY_TYPE_KEY = "safety.anomaly_type"
# That list, as a JSON array of names, beside the dataset's other metadata.
ANOMALY_TYPES_FILE = "meta/bowl_anomaly_types.json"
# uint8 (H, W) per frame and camera: 1 on the pixels of the active anomaly, the ground truth of the
# detector's anomaly maps (docs/decisions/0027-anomaly-maps.md); recorded with an anomaly suite only.
ANOMALY_MASK_PREFIX = "safety.anomaly_mask."
# bool (1,) per frame: the masks are known; False for an anomaly whose injector cannot localise it.
ANOMALY_MASK_KNOWN_KEY = "safety.anomaly_mask_known"


def anomaly_mask_key(camera_key: str) -> str:
    """The mask feature of a camera: observation.images.wrist -> safety.anomaly_mask.wrist."""
    return ANOMALY_MASK_PREFIX + camera_key.rsplit(".", 1)[-1]
