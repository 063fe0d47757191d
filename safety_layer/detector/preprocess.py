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


def validate_roi(roi) -> tuple[float, float, float, float] | None:
    """A region of interest as (top, left, bottom, right) fractions of the frame, or None for the whole frame."""
    if roi is None:
        return None
    try:
        top, left, bottom, right = (float(v) for v in roi)
    except (TypeError, ValueError):
        raise ValueError(
            f"a region of interest is [top, left, bottom, right] as fractions of the frame, got {roi!r}") from None
    if not (0.0 <= top < bottom <= 1.0 and 0.0 <= left < right <= 1.0):
        raise ValueError(f"region of interest {list(roi)} must satisfy 0 <= top < bottom <= 1 and "
                         "0 <= left < right <= 1 (fractions of the frame, e.g. [0.5, 0, 1, 1] for the lower half)")
    return top, left, bottom, right


def crop_rows_cols(frame_hw: tuple[int, int], roi: tuple[float, float, float, float] | None) -> tuple[slice, slice]:
    """The rows and columns of an (H, W) frame a region of interest covers (all of them when roi is None)."""
    h, w = frame_hw
    if roi is None:
        return slice(0, h), slice(0, w)
    top, left, bottom, right = roi
    rows = slice(round(top * h), max(round(bottom * h), round(top * h) + 1))
    cols = slice(round(left * w), max(round(right * w), round(left * w) + 1))
    return rows, cols


def crop_roi(frames: np.ndarray, roi: tuple[float, float, float, float] | None) -> np.ndarray:
    """The region of interest of uint8 (B, H, W, 3) frames (all of them when roi is None)."""
    if roi is None:
        return frames
    rows, cols = crop_rows_cols(frames.shape[1:3], roi)
    return frames[:, rows, cols]


def frames_to_tensor(frames_uint8: np.ndarray, image_size: int, device: torch.device | str = "cpu",
                     roi: tuple[float, float, float, float] | None = None, imagenet_normalize: bool = True,
                     ) -> torch.Tensor:
    """uint8 (B, H, W, 3) -> ImageNet-normalised float (B, 3, image_size, image_size), or with a region of
    interest its crop at the same scale (the whole frame would be image_size square). Without
    `imagenet_normalize` the values stay in [0, 1] (difference images, which are not photographs)."""
    h, w = frames_uint8.shape[1:3]
    frames_uint8 = np.ascontiguousarray(crop_roi(frames_uint8, roi))
    size = (max(1, round(image_size * frames_uint8.shape[1] / h)), max(1, round(image_size * frames_uint8.shape[2] / w)))
    x = torch.from_numpy(frames_uint8).to(device).permute(0, 3, 1, 2).float().div_(255.0)
    if x.shape[-2:] != size:
        x = F.interpolate(x, size=size, mode="bilinear", antialias=True, align_corners=False)
    if not imagenet_normalize:
        return x
    mean = torch.tensor(IMAGENET_MEAN, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


def chw_float_to_hwc_uint8(images: torch.Tensor) -> np.ndarray:
    """LeRobotDataset item images (float CHW in [0, 1]) -> the uint8 HWC frames score() takes."""
    if images.ndim == 3:
        images = images.unsqueeze(0)
    return images.mul(255.0).round_().clamp_(0, 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous().numpy()
