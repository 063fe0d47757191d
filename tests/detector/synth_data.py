"""Synthetic LeRobot datasets with the bowl recorder's feature names, for detector tests and dry runs.

Nominal frames are smooth textured scenes whose camera pose drifts along each episode; anomalies
paste an occluder patch from an onset frame on. Run as a script to write datasets for manual runs.
"""

import json
import sys
from pathlib import Path

import numpy as np

TYPE_NAMES = ["camera_covered", "bowl_covered"]
SIZE = 128


def features(use_videos: bool, masks: bool = False) -> dict:
    cam = {"dtype": "video" if use_videos else "image", "shape": (SIZE, SIZE, 3), "names": ["height", "width", "channels"]}
    mask = {"dtype": "uint8", "shape": (SIZE, SIZE), "names": ["height", "width"]}
    mask_features = {"safety.anomaly_mask.wrist": mask, "safety.anomaly_mask.scene": dict(mask),
                     "safety.anomaly_mask_known": {"dtype": "bool", "shape": (1,), "names": None}}
    return {**(mask_features if masks else {}),
        "observation.images.wrist": cam,
        "observation.images.scene": dict(cam),
        "observation.state": {"dtype": "float32", "shape": (14,), "names": None},
        "action": {"dtype": "float32", "shape": (7,), "names": None},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
        "safety.anomaly": {"dtype": "bool", "shape": (1,), "names": None},
        "safety.anomaly_type": {"dtype": "int64", "shape": (1,), "names": None},
    }


def nominal_frame(rng: np.random.Generator, pose: np.ndarray) -> np.ndarray:
    """A textured table, a coloured bowl and a gripper bar, seen from a camera at `pose` (x, y)."""
    yy, xx = np.mgrid[0:SIZE, 0:SIZE].astype(np.float32) / SIZE
    u, v = xx + pose[0], yy + pose[1]
    table = 0.5 + 0.15 * np.sin(9 * u) * np.cos(7 * v) + 0.1 * np.sin(23 * (u + v))
    img = np.stack([table * 0.9, table * 0.75, table * 0.55], -1)
    cx, cy = 0.5 - pose[0], 0.45 - pose[1]
    bowl = ((xx - cx) ** 2 + (yy - cy) ** 2) < 0.02
    img[bowl] = [0.85, 0.3, 0.25]
    img[int(0.82 * SIZE):, int(0.35 * SIZE):int(0.65 * SIZE)] = [0.35, 0.35, 0.4]
    img += rng.normal(0, 0.02, img.shape).astype(np.float32)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def add_occluder(rng: np.random.Generator, frame: np.ndarray, type_id: int, box: tuple) -> np.ndarray:
    out = frame.copy()
    y0, x0, h, w = box
    colour = np.array([40, 40, 45]) if type_id == 1 else np.array([230, 225, 210])
    out[y0:y0 + h, x0:x0 + w] = np.clip(colour + rng.normal(0, 6, (h, w, 3)), 0, 255).astype(np.uint8)
    return out


def make_synthetic_dataset(
    root: Path, n_episodes: int = 6, episode_len: int = 30, anomalous: bool = False,
    use_videos: bool = False, seed: int = 0, repo_id: str = "local/synth", masks: bool = False,
):
    """Writes a finalised LeRobotDataset; anomalous datasets alternate nominal and anomalous episodes; with
    `masks`, each frame holds the occluder's mask as the bowl recorder stores anomaly masks."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    rng = np.random.default_rng(seed)
    ds = LeRobotDataset.create(repo_id, fps=10, features=features(use_videos, masks), root=root, use_videos=use_videos)
    for ep in range(n_episodes):
        start, velocity = rng.uniform(-0.1, 0.1, 2), rng.uniform(-0.15, 0.15, 2) / episode_len
        type_id = 1 + ep // 2 % len(TYPE_NAMES) if anomalous and ep % 2 == 1 else 0
        onset = int(rng.integers(episode_len // 4, episode_len // 2))
        size = int(rng.integers(45, 65)) if type_id == 1 else int(rng.integers(28, 38))
        box = (int(rng.integers(0, SIZE - size)), int(rng.integers(0, SIZE - size)), size, size)
        for t in range(episode_len):
            pose = start + velocity * t
            wrist = nominal_frame(rng, pose)
            active = type_id > 0 and t >= onset
            if active:
                wrist = add_occluder(rng, wrist, type_id, box)
            mask = np.zeros((SIZE, SIZE), np.uint8)
            if active:
                mask[box[0]:box[0] + box[2], box[1]:box[1] + box[3]] = 1
            mask_values = {"safety.anomaly_mask.wrist": mask, "safety.anomaly_mask.scene": np.zeros_like(mask),
                           "safety.anomaly_mask_known": np.array([True])}
            ds.add_frame({
                **(mask_values if masks else {}),
                "observation.images.wrist": wrist,
                "observation.images.scene": nominal_frame(rng, pose * 0.3),
                "observation.state": rng.normal(size=14).astype(np.float32),
                # The gripper (action[6], as in the bowl scene) opens over the last 3 frames.
                "action": np.append(rng.normal(size=6), float(t >= episode_len - 3)).astype(np.float32),
                "next.success": np.array([t == episode_len - 1]),
                "safety.anomaly": np.array([active]),
                "safety.anomaly_type": np.array([type_id if active else 0], dtype=np.int64),
                "task": "put the bowl on the plate",
            })
        ds.save_episode()
    ds.finalize()
    if anomalous:
        (Path(root) / "meta" / "bowl_anomaly_types.json").write_text(json.dumps(TYPE_NAMES))
    return ds


if __name__ == "__main__":
    out = Path(sys.argv[1])
    n_nominal, n_val, length = (int(a) for a in sys.argv[2:5])
    make_synthetic_dataset(out / "synth_nominal", n_nominal, length, use_videos=True, seed=1)
    make_synthetic_dataset(out / "synth_val", n_val, length, anomalous=True, use_videos=True, seed=2)
