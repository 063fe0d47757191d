"""How video encoding shifts detector scores: raw renders versus the same frames decoded from a dataset.

    uv run python eval/bench_codec_shift.py --detector_path=outputs/detector_octo --n_episodes=12

Records the same seeded expert episodes twice with bowl-record, once with LeRobot's default lossy
encoding (crf 30, yuv420p) and once with the recorder's lossless default, re-renders them raw (the
env and the expert are deterministic per seed), and reports per encoding the pixel gap to the raw
frames and the detector's median / p95 score and per-frame false-alarm rate on raw and decoded frames.
"""

import argparse
import json
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from emit import emit
from lerobot.configs.video import RGBEncoderConfig
from lerobot_env_bowl.configuration_bowl import BowlEnvConfig
from lerobot_env_bowl.record import EPISODES_FILE, ExpertActor, RecordConfig, record, record_episode

from safety_layer import AnomalyDetector
from safety_layer.detector.data import load_frames

ENCODINGS = {"lossy (LeRobot default: crf 30, yuv420p)": RGBEncoderConfig(vcodec="h264", pix_fmt="yuv420p", crf=30),
             "lossless (bowl-record default: crf 0, yuv444p)": RGBEncoderConfig(vcodec="h264", pix_fmt="yuv444p", crf=0)}


def record_dataset(root: Path, n_episodes: int, seed: int, video: RGBEncoderConfig) -> None:
    cfg = RecordConfig.__new__(RecordConfig)  # skip __post_init__'s CLI parsing
    cfg.__dict__.update(root=root, n_episodes=n_episodes, seed=seed, repo_id="local/codec", policy=None,
                        anomalies=None, env=BowlEnvConfig(), resume=False, keep_failures=True, expert_noise=1.0,
                        video=video, device="cpu")
    record(cfg)


def raw_frames(root: Path, camera: str) -> np.ndarray:
    """The dataset's episodes rendered again, uncompressed, from their recorded seeds."""
    env_cfg = BowlEnvConfig()
    env = gym.make(env_cfg.gym_id, disable_env_checker=True, **env_cfg.gym_kwargs)
    actor = ExpertActor(env, noise=1.0)
    frames = []
    for line in (root / EPISODES_FILE).read_text().splitlines():
        seed = json.loads(line)["seed"]
        actor.seed(seed)
        frames += [f[camera] for f in record_episode(env, actor, seed, [])[0]]
    env.close()
    return np.stack(frames)


def score_stats(det: AnomalyDetector, frames: np.ndarray) -> dict:
    scores = np.concatenate([det.score(frames[i:i + 256]) for i in range(0, len(frames), 256)])
    return {"median": float(np.median(scores)), "p95": float(np.quantile(scores, 0.95)),
            "false_alarm_rate": float((scores >= det.threshold).mean())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detector_path", required=True)
    parser.add_argument("--threshold", default="conformal", help="the detector's stored operating point")
    parser.add_argument("--n_episodes", type=int, default=12)
    parser.add_argument("--seed", type=int, default=700_000)
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    det = AnomalyDetector.from_pretrained(args.detector_path)
    det.use_threshold(args.threshold)
    result = {"detector": args.detector_path, "threshold": det.threshold, "n_episodes": args.n_episodes}
    with tempfile.TemporaryDirectory() as tmp:
        raw = None
        for i, (name, video) in enumerate(ENCODINGS.items()):
            root = Path(tmp) / f"encoding_{i}"
            record_dataset(root, args.n_episodes, args.seed, video)
            decoded = load_frames("local/codec", root, det.camera_key, progress=False).frames
            raw = raw_frames(root, det.camera_key) if raw is None else raw
            if raw.shape != decoded.shape:
                raise RuntimeError(f"re-rendered {raw.shape} frames, decoded {decoded.shape}: the episodes differ")
            gap = np.abs(raw.astype(np.int16) - decoded.astype(np.int16))
            result[name] = {"pixel_gap_mean": float(gap.mean()), "pixel_gap_max": int(gap.max()),
                            "decoded": score_stats(det, decoded)}
        result["raw"] = score_stats(det, raw)
    emit(result, args.output)


if __name__ == "__main__":
    main()
