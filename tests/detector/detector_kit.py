"""A small real detector built in memory, shared by the detector tests."""

import torch

from safety_layer import AnomalyDetector
from safety_layer.detector.backbone import build_backbone, feature_dim
from safety_layer.detector.bank import MemoryBank


def make_detector(bank_frames, image_size=64, threshold=1.0, feature_layer="layer4",
                  camera_key="observation.images.wrist", **kwargs) -> AnomalyDetector:
    """A real detector (random-init resnet18) whose bank holds `bank_frames`."""
    torch.manual_seed(0)
    det = AnomalyDetector(
        build_backbone("resnet18", "random", feature_layer=feature_layer),
        MemoryBank.from_raw_features(torch.zeros(2, feature_dim("resnet18", feature_layer))),
        arch="resnet18", camera_key=camera_key, frame_hw=bank_frames.shape[1:3],
        image_size=image_size, threshold=threshold, **kwargs,
    )
    det.bank = MemoryBank.from_raw_features(det.features(bank_frames), index_type=kwargs.get("index", "exact"))
    return det
