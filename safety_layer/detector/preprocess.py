"""One preprocessing path shared by training, bank building and run-time scoring.

A detector whose bank was built from differently prepared pixels than the frames it later scores
reports a domain shift that is not there, so every consumer goes through these functions.
"""

import numpy as np
import torch
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def validate_frames(frames: np.ndarray, expected_hw: tuple[int, int] | None = None) -> np.ndarray:
    """Checks a batch of camera frames and returns it as a contiguous uint8 (B, H, W, 3) array."""
    if isinstance(frames, torch.Tensor):
        raise TypeError("frames must be a numpy uint8 array shaped (B, H, W, 3), got a torch.Tensor")
    frames = np.asarray(frames)
    if frames.dtype != np.uint8:
        if np.issubdtype(frames.dtype, np.floating) and np.isnan(frames).any():
            raise ValueError("frames contain NaN; the detector takes uint8 frames shaped (B, H, W, 3)")
        raise TypeError(f"frames must be uint8 in [0, 255] shaped (B, H, W, 3), got dtype {frames.dtype}")
    if frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must be shaped (B, H, W, 3), got {frames.shape}")
    if frames.shape[0] == 0:
        raise ValueError("frames is an empty batch")
    if expected_hw is not None and tuple(frames.shape[1:3]) != tuple(expected_hw):
        raise ValueError(
            f"frames are {frames.shape[1]}x{frames.shape[2]} but this detector was trained on "
            f"{expected_hw[0]}x{expected_hw[1]} frames of its camera"
        )
    return np.ascontiguousarray(frames)


def frames_to_tensor(frames_uint8: np.ndarray, image_size: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """uint8 (B, H, W, 3) -> ImageNet-normalised float (B, 3, image_size, image_size)."""
    x = torch.from_numpy(frames_uint8).to(device).permute(0, 3, 1, 2).float().div_(255.0)
    if x.shape[-2:] != (image_size, image_size):
        x = F.interpolate(x, size=(image_size, image_size), mode="bilinear", antialias=True, align_corners=False)
    mean = torch.tensor(IMAGENET_MEAN, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


def chw_float_to_hwc_uint8(images: torch.Tensor) -> np.ndarray:
    """LeRobotDataset item images (float CHW in [0, 1]) -> the uint8 HWC frames score() takes."""
    if images.ndim == 3:
        images = images.unsqueeze(0)
    return images.mul(255.0).round_().clamp_(0, 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous().numpy()
