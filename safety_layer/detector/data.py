"""Reading one camera's frames and the anomaly labels out of a LeRobotDataset, episode by episode.

`LeRobotDataset.__getitem__` decodes a video seek per frame and converts to float; here each
episode's frames are decoded in one call as uint8, the form score() takes at run time.
"""

import io
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from tqdm import tqdm

from safety_layer.labels import ANOMALY_KEY, ANOMALY_TYPE_KEY, ANOMALY_TYPES_FILE

SUCCESS_KEY = "next.success"
STATE_KEY = "observation.state"
LOSSLESS_PIX_FMTS = ("yuv444p", "gbrp", "rgb24", "bgr24")
log = logging.getLogger(__name__)


@dataclass
class FrameSet:
    """Frames of one camera with per-frame episode ids and (when the dataset has them) anomaly labels."""

    frames: np.ndarray  # uint8 (N, H, W, 3)
    episode_index: np.ndarray  # int64 (N,)
    frame_index: np.ndarray  # int64 (N,)
    anomaly: np.ndarray | None  # bool (N,)
    anomaly_type: np.ndarray | None  # int64 (N,), 0 = none, else 1 + index into type_names
    type_names: list[str]
    success: np.ndarray | None = None  # bool (N,): the dataset's per-frame `next.success`, when it has one
    states: np.ndarray | None = None  # float64 (N, S): the robot state (`load_frames`' state_key), when recorded

    def __len__(self) -> int:
        return len(self.frames)

    def select(self, mask: np.ndarray) -> "FrameSet":
        return FrameSet(
            self.frames[mask], self.episode_index[mask], self.frame_index[mask],
            None if self.anomaly is None else self.anomaly[mask],
            None if self.anomaly_type is None else self.anomaly_type[mask],
            self.type_names,
            None if self.success is None else self.success[mask],
            None if self.states is None else self.states[mask],
        )

    def successful_episodes(self) -> np.ndarray:
        """Episodes that reached success at some frame (a failed rollout is not a nominal execution)."""
        if self.success is None:
            raise ValueError(f"the dataset has no per-frame {SUCCESS_KEY!r}, so successful episodes are unknown")
        return np.unique(self.episode_index[self.success])

    def concat(self, other: "FrameSet") -> "FrameSet":
        """Both sets' frames, `other`'s episodes renumbered after this one's; labels only where both have
        them (types only with the same type names)."""
        offset = int(self.episode_index.max()) + 1 if len(self) else 0
        def both(a, b):
            return None if a is None or b is None else np.concatenate([a, b])
        return FrameSet(np.concatenate([self.frames, other.frames]),
                        np.concatenate([self.episode_index, other.episode_index + offset]),
                        np.concatenate([self.frame_index, other.frame_index]),
                        both(self.anomaly, other.anomaly),
                        both(self.anomaly_type, other.anomaly_type) if self.type_names == other.type_names else None,
                        self.type_names, both(self.success, other.success), both(self.states, other.states))

    def select_episodes(self, episodes) -> "FrameSet":
        return self.select(np.isin(self.episode_index, np.asarray(list(episodes))))

    @property
    def episodes(self) -> np.ndarray:
        return np.unique(self.episode_index)

    def type_name(self, type_id: int) -> str:
        if type_id == 0:
            return "none"
        return self.type_names[type_id - 1] if type_id - 1 < len(self.type_names) else f"type_{type_id - 1}"


def lossy_video_note(feature: dict) -> str | None:
    """Why frames decoded from this video feature differ from the raw camera frames scored at run time."""
    if feature.get("dtype") != "video":
        return None
    info = feature.get("info") or {}
    pix_fmt, crf = info.get("video.pix_fmt"), info.get("video.crf")
    problems = []
    if pix_fmt is not None and pix_fmt not in LOSSLESS_PIX_FMTS:
        problems.append(f"pix_fmt {pix_fmt} subsamples colour")
    if crf is not None and crf > 0:
        problems.append(f"crf {crf} is lossy")
    if not problems:
        return None
    return (f"{' and '.join(problems)}: the detector learns and calibrates on compressed frames but scores "
            "raw ones at run time, which raises nominal scores (false alarms). Record detector data "
            "losslessly (bowl-record's default; LeRobot: pix_fmt yuv444p, crf 0)")


def _column(table, name: str) -> np.ndarray:
    values = table.column(name).to_pylist()
    return np.asarray([v[0] if isinstance(v, list) else v for v in values])


def require_local_dataset(root: str | Path | None, what: str = "the dataset root") -> Path:
    """`root` as the directory of a local LeRobotDataset, or a clear error naming `what` (the flag). Without
    it LeRobot would look the repo id up on the Hugging Face Hub, and nothing is ever downloaded here."""
    if root is None or str(root) == "":
        raise ValueError(f"give {what}=DIR, the directory of a recorded LeRobotDataset: datasets are read from "
                         "local directories only, never downloaded")
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{what}={root}: no such directory; record the dataset (e.g. with bowl-record) or "
                                "give the directory it was recorded to")
    if not (root / "meta" / "info.json").is_file():
        raise FileNotFoundError(f"{what}={root} is not a LeRobotDataset (no meta/info.json): give the dataset's "
                                "root directory, the one holding meta/, data/ and videos/")
    return root


# torchcodec decoded the recommended detector's datasets to the same pixels as pyav, 1.4-2.3x faster
# (docs/decisions/0033-channels-last.md).
VIDEO_BACKEND = "torchcodec"


def load_frames(
    repo_id: str, root: str | Path | None, camera_key: str, episodes: list[int] | None = None,
    video_backend: str = VIDEO_BACKEND, progress: bool = True, state_key: str = STATE_KEY,
) -> FrameSet:
    """Loads every frame of `camera_key` (uint8 HWC) with labels, and the `state_key` column when the
    dataset has it; clear errors for unusable datasets."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.datasets.video_utils import decode_video_frames

    root = require_local_dataset(root)
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    if camera_key not in meta.features:
        raise KeyError(
            f"camera key {camera_key!r} is not in dataset {repo_id} ({root}); its camera keys are "
            f"{meta.camera_keys} (all features: {sorted(meta.features)})"
        )
    if camera_key not in meta.camera_keys:
        raise ValueError(f"{camera_key!r} in {repo_id} is a {meta.features[camera_key]['dtype']} feature, not a camera")
    note = lossy_video_note(meta.features[camera_key])
    if note is not None:
        log.warning("%s %s: %s", repo_id, camera_key, note)
    if meta.total_episodes == 0 or meta.total_frames == 0:
        raise ValueError(f"dataset {repo_id} at {root} is empty (0 episodes / frames)")
    ds = LeRobotDataset(repo_id, root=root, episodes=episodes, video_backend=video_backend, return_uint8=True)
    table = ds.hf_dataset.data
    if table.num_rows == 0:
        raise ValueError(f"dataset {repo_id} at {root} has no frames in episodes {episodes}")
    episode_index = _column(table, "episode_index").astype(np.int64)
    frame_index = _column(table, "frame_index").astype(np.int64)
    timestamps = _column(table, "timestamp").astype(np.float64)
    anomaly = _column(table, ANOMALY_KEY).astype(bool) if ANOMALY_KEY in table.column_names else None
    anomaly_type = (
        _column(table, ANOMALY_TYPE_KEY).astype(np.int64) if ANOMALY_TYPE_KEY in table.column_names else None
    )
    success = _column(table, SUCCESS_KEY).astype(bool) if SUCCESS_KEY in table.column_names else None
    states = (np.asarray(table.column(state_key).to_pylist(), dtype=np.float64)
              if state_key in table.column_names else None)
    frames = np.empty((table.num_rows, *meta.features[camera_key]["shape"]), dtype=np.uint8)
    is_video = camera_key in meta.video_keys
    image_column = None if is_video else table.column(camera_key).to_pylist()
    for ep in tqdm(np.unique(episode_index), desc=f"decode {Path(str(root)).name}", disable=not progress):
        rows = np.flatnonzero(episode_index == ep)
        if is_video:
            offset = meta.episodes[int(ep)][f"videos/{camera_key}/from_timestamp"]
            decoded = decode_video_frames(
                Path(ds.root) / meta.get_video_file_path(int(ep), camera_key),
                [offset + float(t) for t in timestamps[rows]], ds.tolerance_s, video_backend, return_uint8=True,
            )
            frames[rows] = _to_hwc_uint8(decoded)
        else:
            for r in rows:
                frames[r] = np.asarray(Image.open(io.BytesIO(image_column[r]["bytes"])).convert("RGB"))
    return FrameSet(frames, episode_index, frame_index, anomaly, anomaly_type, _type_names(ds.root), success,
                    states)


def _to_hwc_uint8(decoded: torch.Tensor) -> np.ndarray:
    if decoded.dtype != torch.uint8:
        decoded = decoded.mul(255.0).round_().clamp_(0, 255).to(torch.uint8)
    return decoded.permute(0, 2, 3, 1).numpy()


def _type_names(root: Path) -> list[str]:
    path = Path(root) / ANOMALY_TYPES_FILE
    if not path.is_file():
        return []
    names = json.loads(path.read_text())
    return [str(n) for n in names] if isinstance(names, list) else []
