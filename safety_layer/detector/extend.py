"""Adding nominal frames to a trained detector's memory banks, without retraining its backbones.

A memory bank only holds what nominal runs showed. A policy guarded by the layer also reaches views that
no unguarded nominal run does: after a recovery it resumes from where the layer stopped or reset it, in
a scene an anomaly may have left changed (a bowl put back, a bowl moved). Such frames, once a person (or
the simulator's ground truth) labels them nominal, are ordinary bank entries: their features are
z-scored with the bank's own statistics, which stay as they are, so the thresholds keep their units.
The shipped detectors add none: measured in closed loop, the extended banks lost more paired episodes
than they won (docs/decisions/0015-guarded-views-in-the-bank.md).
"""

import numpy as np
import torch

from safety_layer.detector.bank import MemoryBank
from safety_layer.detector.data import FrameSet
from safety_layer.detector.detector import AnomalyDetector
from safety_layer.detector.motion import MotionDetector, lagged_differences, lagged_states
from safety_layer.labels import ANOMALY_KEY, ANOMALY_TYPE_KEY

FRAME_SELECTIONS = ("nominal", "after_anomaly")


def nominal_mask(frames: FrameSet, selection: str = "nominal", history: int = 0) -> np.ndarray:
    """Frames labelled nominal (`ANOMALY_KEY` false) whose `history` predecessors in the episode are
    labelled nominal too (a temporal member's feature spans them). With `after_anomaly`, only those
    that come after an anomalous frame of their episode: the views reached once an anomaly is over."""
    if selection not in FRAME_SELECTIONS:
        raise ValueError(f"unknown frame selection {selection!r}; choose one of {FRAME_SELECTIONS}")
    if frames.anomaly is None:
        raise ValueError(f"the dataset has no per-frame {ANOMALY_KEY!r} labels, so its nominal frames are unknown; "
                         "label the frames a person judged nominal (false) and anomalous (true)")
    keep = np.zeros(len(frames), dtype=bool)
    for episode in frames.episodes:
        rows = np.flatnonzero(frames.episode_index == episode)
        rows = rows[np.argsort(frames.frame_index[rows])]
        anomalous = frames.anomaly[rows]
        clean = ~anomalous
        for shift in range(1, history + 1):
            clean[shift:] &= ~anomalous[:-shift]
        if selection == "after_anomaly":
            clean &= np.cumsum(anomalous) > 0
        keep[rows] = clean
    return keep


def without_episodes_of_types(frames: FrameSet, types: list[str]) -> FrameSet:
    """`frames` less the episodes with an anomalous frame of one of `types`. For anomalies that leave the
    scene changed (a bowl put back elsewhere, a bowl moved) the views after them are labelled nominal,
    yet an arm heading for the bowl's old spot sees what the anomaly itself showed: an empty table."""
    if not types:
        return frames
    if frames.anomaly_type is None:
        raise ValueError(f"the dataset has no per-frame {ANOMALY_TYPE_KEY!r}, so episodes cannot be left out by type")
    unknown = set(types) - set(frames.type_names)
    if unknown:
        raise ValueError(f"anomaly type(s) {sorted(unknown)} are not among the dataset's types {frames.type_names}")
    ids = [1 + frames.type_names.index(name) for name in types]
    excluded = np.unique(frames.episode_index[np.isin(frames.anomaly_type, ids)])
    return frames.select(~np.isin(frames.episode_index, excluded))


def extend_bank(bank: MemoryBank, raw_features: torch.Tensor) -> MemoryBank:
    """`bank` with `raw_features` added, z-scored with the bank's statistics; the index kind and its
    parameters stay, and a sparse-scaled bank's spacings are measured again over all its entries."""
    if raw_features.ndim != 2 or raw_features.shape[1] != bank.dim:
        raise ValueError(f"features to add are {tuple(raw_features.shape)}, the bank holds dimension {bank.dim}")
    features = torch.cat([bank.features, bank.normalize(raw_features)])
    return MemoryBank(features, bank.mean, bank.std, index_type=bank.index_type, k=bank.k, ivf_nlist=bank.ivf_nlist,
                      ivf_nprobe=bank.ivf_nprobe, hnsw_m=bank.hnsw_m, sparse_scaling=bank.sparse_scaling)


def member_features(det: AnomalyDetector, frames: FrameSet, selection: str) -> torch.Tensor:
    """Raw features of `frames`' selected nominal frames as `det` computes them: a frame member's of the
    frames, a temporal member's of each frame's difference to the frame `lag` earlier (joined by the
    robot states at both ends when it is state-conditioned)."""
    if not isinstance(det, MotionDetector):
        keep = nominal_mask(frames, selection)
        return det.features(frames.frames[keep]) if keep.any() else torch.empty(0, det.feature_dim)
    keep = nominal_mask(frames, selection, history=det.lag)
    if not keep.any():
        return torch.empty(0, det.feature_dim)
    index = dict(episode_index=frames.episode_index, frame_index=frames.frame_index, lag=det.lag)
    features = det.features(lagged_differences(frames.frames, **index)[keep])
    if det.state_key is None:
        return features
    if frames.states is None:
        raise ValueError(f"the temporal member judges the arm's motion from {det.state_key!r}, which the frames' "
                         "dataset does not hold")
    return torch.cat([features, torch.from_numpy(lagged_states(frames.states, indices=det.state_indices,
                                                               **index)[keep])], dim=1)
