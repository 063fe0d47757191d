"""Checks of one observation before the layer judges it: the state (one env's, finite where read), and every
view the detector needs, converted to what it scores. Each returns the first problem found, in words, so
the layer can hold still and say why (it fails safe, never open)."""

import numpy as np
import torch

from safety_layer.detector.scorer import AnomalyScorer


def read_state(observation: dict, state_key: str, needed: list[int],
               state_dim: int | None = None) -> tuple[np.ndarray | None, str | None]:
    """One env's state vector as float64, with the values at `needed` finite; the layer judges one env
    at a time, so a batch of several is a problem too."""
    state = observation.get(state_key)
    if state is None:
        return None, f"missing {state_key}"
    state, problem = _real_array(state, state_key)
    if problem is not None:
        return None, problem
    if state.ndim >= 2 and state.shape[0] != 1:
        return None, (f"{state_key} holds a batch of {state.shape[0]}: the safety layer runs one env at a time "
                      "(batch size 1; safety-eval runs episodes sequentially)")
    if state.ndim > 2:
        return None, f"{state_key} has shape {state.shape}, expected (S,) or (1, S)"
    state = state.reshape(-1)
    if state_dim is not None and len(state) != state_dim:
        return None, f"{state_key} has {len(state)} values, layout.state_dim is {state_dim}"
    if max(needed) >= len(state):
        return None, f"{state_key} has {len(state)} values, the layout reads indices {sorted(set(needed))}"
    if not np.all(np.isfinite(state[needed])):
        return None, f"non-finite {state_key} at the layout's indices"
    return state, None


def _real_array(value, key: str) -> tuple[np.ndarray | None, str | None]:
    """`value` as a float64 array, unless it is not real numbers (text, complex, ragged, an object)."""
    try:
        value = value.detach().cpu() if isinstance(value, torch.Tensor) else value
        array = np.asarray(value)
        if array.dtype.kind not in "biuf":
            return None, f"{key} is not numeric (dtype {array.dtype})"
        return array.astype(np.float64), None
    except (TypeError, ValueError, RuntimeError) as error:
        return None, f"{key} is not numeric ({type(error).__name__}: {error})"


def detector_views(observation: dict, detector: AnomalyScorer, frame_shape: list[int] | None,
                   kept: tuple[str, ...] | None = None) -> tuple[dict[str, np.ndarray], str | None]:
    """Every camera the detector judges, as uint8 (1, H, W, 3), and any state it judges them with, as
    float64 (1, S); the first problem found, if any. With `kept`, all are checked but only those keys
    are returned."""
    views = {}
    for key in detector.camera_keys:
        keep = kept is None or key in kept
        try:
            frame, problem = camera_frame(observation, key, frame_shape, convert=keep)
        except (TypeError, ValueError, RuntimeError) as error:  # a frame numpy cannot read (empty, odd dtype)
            frame, problem = None, f"camera {key} cannot be read ({type(error).__name__}: {error})"
        if problem is not None:
            return views, problem
        if keep:
            views[key] = frame
    for key in detector.state_keys:
        if key not in observation:
            return views, f"missing {key}, which the detector judges the frames with"
        value, problem = _real_array(observation[key], key)
        if problem is not None:
            return views, problem
        value = value.reshape(1, -1)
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
