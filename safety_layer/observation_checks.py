"""Checks of one observation before the layer judges it: the batch, the end-effector position, and every
view the detector needs, converted to what it scores. Each returns the first problem found, in words, so
the layer can hold still and say why (it fails safe, never open)."""

import numpy as np
import torch

from safety_layer.detector.scorer import AnomalyScorer


def check_batch(observation: dict, state_key: str) -> None:
    """Raises unless the observation holds one env's step: the layer judges one env at a time."""
    state = observation.get(state_key)
    batch = 1 if state is None or state.ndim < 2 else state.shape[0]
    if batch != 1:
        raise ValueError(f"the safety layer runs one env at a time; got batch size {batch}. "
                         "Use --eval.batch_size=1 (safety-eval runs episodes sequentially).")


def read_ee_pos(observation: dict, state_key: str, indices: list[int]) -> tuple[np.ndarray | None, str | None]:
    """The end-effector position at `indices` of the state, as float64."""
    check_batch(observation, state_key)
    state = observation.get(state_key)
    if state is None:
        return None, f"missing {state_key}"
    state = torch.as_tensor(state).detach().cpu().reshape(-1).double().numpy()
    if max(indices) >= len(state):
        return None, f"{state_key} has {len(state)} values, EE indices are {indices}"
    ee_pos = state[indices]
    if not np.all(np.isfinite(ee_pos)):
        return None, "non-finite EE position"
    return ee_pos, None


def detector_views(observation: dict, detector: AnomalyScorer, frame_shape: list[int] | None,
                   kept: tuple[str, ...] | None = None) -> tuple[dict[str, np.ndarray], str | None]:
    """Every camera the detector judges, as uint8 (1, H, W, 3), and any state it judges them with, as
    float64 (1, S); the first problem found, if any. With `kept`, all are checked but only those keys
    are returned."""
    views = {}
    for key in detector.camera_keys:
        keep = kept is None or key in kept
        frame, problem = camera_frame(observation, key, frame_shape, convert=keep)
        if problem is not None:
            return views, problem
        if keep:
            views[key] = frame
    for key in detector.state_keys:
        if key not in observation:
            return views, f"missing {key}, which the detector judges the frames with"
        value = observation[key]
        value = value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)
        value = value.astype(np.float64).reshape(1, -1)
        if not np.isfinite(value).all():
            return views, f"{key} holds NaN or inf"
        if kept is None or key in kept:
            views[key] = value
    return views, None


def camera_frame(observation: dict, key: str, frame_shape: list[int] | None,
                 convert: bool = True) -> tuple[np.ndarray | None, str | None]:
    """One camera as uint8 (1, H, W, 3), undoing preprocess_observation's float CHW; with `convert`
    false only checked (the array returned is then a view of the input, in its own dtype)."""
    if key not in observation:
        cams = sorted(k for k in observation if "image" in k)
        return None, f"missing camera {key} (observation has {cams})"
    frame = observation[key]
    if isinstance(frame, torch.Tensor):
        frame = frame.detach().cpu()
        if frame.ndim == 4 and frame.shape[1] == 3:
            frame = frame.permute(0, 2, 3, 1)
        # One copy for a frame that is kept; every later pass then reads contiguous memory.
        frame = (frame.contiguous() if convert else frame).numpy()
    frame = np.asarray(frame)
    if frame.ndim == 3:
        frame = frame[None]
    if frame.ndim != 4 or frame.shape[0] != 1 or frame.shape[-1] != 3:
        return None, f"camera {key} has shape {tuple(frame.shape)}, expected (1, H, W, 3) or (1, 3, H, W)"
    if frame_shape is not None and list(frame.shape[1:]) != list(frame_shape):
        return None, f"camera {key} frame {tuple(frame.shape[1:])} != configured {tuple(frame_shape)}"
    if frame.dtype == np.uint8:
        return frame, None
    if not np.issubdtype(frame.dtype, np.floating):
        return None, f"camera {key} has dtype {frame.dtype}, expected uint8 or float in [0, 1]"
    if not (frame.min() >= 0.0 and frame.max() <= 1.0):  # also false for NaN; name which it is
        if not np.all(np.isfinite(frame)):
            return None, f"camera {key} frame contains NaN/inf"
        return None, f"camera {key} float frame outside [0, 1]"
    return (np.round(frame * 255.0).astype(np.uint8) if convert else frame), None
