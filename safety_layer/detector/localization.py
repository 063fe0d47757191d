"""How well the anomaly maps localise: pixel-level AUROC of the maps against the recorded anomaly masks.

The standard localisation metric (MVTec AD): every pixel of the evaluated frames is a sample, labelled by
the mask of the anomaly active in its frame (`safety_layer.labels`), scored by its map value. Frames whose
masks are not known (an anomaly its injector cannot localise) are left out; nominal frames give only
negatives. Per anomaly type (its frames and the nominal ones) and pooled over types and cameras.
"""

from dataclasses import dataclass

import numpy as np
from sklearn.metrics import roc_auc_score

from safety_layer.detector.data import FrameSet, load_frames, require_local_dataset
from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.labels import ANOMALY_MASK_KNOWN_KEY, anomaly_mask_key


def pixel_auroc(maps: np.ndarray, masks: np.ndarray) -> float:
    """ROC AUC of (N, H, W) map values against bool (N, H, W) masks over all pixels; NaN with one class."""
    labels = np.asarray(masks, bool).ravel()
    if labels.all() or not labels.any():
        return float("nan")
    return float(roc_auc_score(labels, np.asarray(maps, np.float64).ravel()))


@dataclass
class MaskSet:
    """A camera's recorded anomaly masks, frame by frame in the dataset's order."""

    masks: np.ndarray  # bool (N, H, W)
    known: np.ndarray  # bool (N,)


def load_masks(repo_id: str, root, camera_key: str, episodes: list[int] | None = None) -> MaskSet:
    """The masks `bowl-record` stores beside a camera's frames, or a clear error for a dataset without them."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = require_local_dataset(root)
    key = anomaly_mask_key(camera_key)
    ds = LeRobotDataset(repo_id, root=root, episodes=episodes)
    table = ds.hf_dataset.data
    if key not in table.column_names or ANOMALY_MASK_KNOWN_KEY not in table.column_names:
        raise KeyError(f"dataset {root} holds no anomaly masks ({key!r}, {ANOMALY_MASK_KNOWN_KEY!r}): record it "
                       "with bowl-record --anomalies=... (masks are stored from this version on)")
    h, w = ds.meta.features[key]["shape"]
    column = table.column(key).combine_chunks()
    values = column.storage.flatten().flatten().to_numpy(zero_copy_only=False)
    known = np.asarray(table.column(ANOMALY_MASK_KNOWN_KEY).to_pylist(), bool).reshape(-1)
    return MaskSet(values.reshape(len(column), h, w).astype(bool), known)


def localization_report(detector: AnomalyScorer, frames: dict[str, FrameSet], masks: dict[str, MaskSet],
                        batch: int = 64) -> dict:
    """{"pooled": AUROC, "per_type": {type: AUROC}, "per_camera": {camera: AUROC}, "frames": {...}} of the
    detector's maps of every frame with known masks, for the cameras it localises. `frames` and `masks`
    hold the same frames per camera (`load_frames`, `load_masks`)."""
    first = next(iter(frames.values()))
    if first.anomaly_type is None:
        raise ValueError("the frames carry no anomaly type labels (safety.anomaly_type)")
    known = np.logical_and.reduce([m.known for m in masks.values()])
    rows = np.flatnonzero(known)
    maps: dict[str, np.ndarray] = {}
    for start in range(0, len(rows), batch):
        part = rows[start:start + batch]
        for key, heat in detector.anomaly_maps({k: f.frames[part] for k, f in frames.items()}).items():
            maps.setdefault(key, []).append(heat)
    if not maps:
        raise ValueError("the detector maps no camera: its frame members have no patch bank (retrain it)")
    maps = {k: np.concatenate(v) for k, v in maps.items()}
    truth = {k: masks[k].masks[rows] for k in maps}
    types = first.anomaly_type[rows]
    nominal = types == 0

    def auroc(select: np.ndarray, cameras) -> float:
        return pixel_auroc(np.concatenate([maps[k][select] for k in cameras]),
                           np.concatenate([truth[k][select] for k in cameras]))

    per_type = {first.type_name(int(t)): auroc(nominal | (types == t), maps) for t in np.unique(types) if t != 0}
    everything = np.ones(len(rows), bool)
    return {"pooled": auroc(everything, maps), "per_type": per_type,
            "per_camera": {k: auroc(everything, [k]) for k in maps},
            "frames": {"evaluated": int(len(rows)), "anomalous": int((~nominal).sum()),
                       "masks_unknown": int((~known).sum())}}


def evaluate_dataset(detector: AnomalyScorer, repo_id: str, root, episodes: list[int] | None = None,
                     progress: bool = False) -> dict:
    """`localization_report` of a recorded dataset with masks (`bowl-record --anomalies=...`)."""
    keys = list(detector.camera_keys)
    frames = {k: load_frames(repo_id, root, k, episodes, progress=progress) for k in keys}
    masks = {k: load_masks(repo_id, root, k, episodes) for k in keys}
    return localization_report(detector, frames, masks)
