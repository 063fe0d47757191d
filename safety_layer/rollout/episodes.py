"""Seeded episodes through LeRobot's rollout loop on a robot that can start them and report how they
ended (a simulator): the with/without-layer success numbers of docs/rollout.md. Simulated time: ticks
run back to back, as in safety-eval, so a slow CPU changes no outcome."""

import json
import time
from dataclasses import dataclass
from pathlib import Path
from threading import Event
from typing import Protocol, runtime_checkable

from lerobot.rollout import build_rollout_context
from lerobot.utils.constants import OBS_STR
from lerobot.utils.feature_utils import build_dataset_frame

from safety_layer.rollout.build import install_guard, layer_config, load_artifacts
from safety_layer.rollout.config import SafetyRolloutConfig


class EpisodeOutcome(Protocol):
    is_success: bool
    outcome: str  # "" while the episode runs
    anomaly: bool


@runtime_checkable
class EpisodicRobot(Protocol):
    """A robot that starts seeded episodes and reports their ground truth (never in its observation)."""

    def start_episode(self, seed: int | None = None) -> None: ...

    def ground_truth(self) -> EpisodeOutcome: ...


@dataclass
class SafetyEpisodesConfig(SafetyRolloutConfig):
    n_episodes: int = 50
    seed: int = 200000  # episode i starts from seed + i
    max_episode_s: float = 20.0
    output_dir: Path = Path("outputs/safety_episodes")


def run_episodes(cfg: SafetyEpisodesConfig) -> dict:
    guarded = cfg.safety.enabled
    if guarded:
        layer_cfg = layer_config(cfg)
        detector, success_model = load_artifacts(cfg, layer_cfg)
    ctx = build_rollout_context(cfg, Event())
    robot = ctx.hardware.robot_wrapper.inner
    if not isinstance(robot, EpisodicRobot):
        raise TypeError(f"--robot.type={cfg.robot.type} cannot start seeded episodes (EpisodicRobot): "
                        "these numbers need a simulated robot such as bowl_sim")
    guard = install_guard(ctx, layer_cfg, detector, success_model, cfg) if guarded else None
    wrapper, engine = ctx.hardware.robot_wrapper, ctx.policy.inference
    engine.start()
    results = []
    try:
        for episode in range(cfg.n_episodes):
            robot.start_episode(cfg.seed + episode)
            engine.reset()
            if guard is not None:
                guard.reset()
            start, anomalous = time.perf_counter(), False
            for _ in range(round(cfg.max_episode_s * cfg.fps)):
                observation = wrapper.get_observation()
                frame = build_dataset_frame(ctx.data.dataset_features,
                                            ctx.processors.robot_observation_processor(observation), prefix=OBS_STR)
                action = engine.get_action(frame)
                if action is not None:
                    wrapper.send_action({k: float(action[i]) for i, k in enumerate(ctx.data.ordered_action_keys)})
                truth = robot.ground_truth()
                anomalous = anomalous or truth.anomaly
                if truth.outcome:
                    break
            results.append({"seed": cfg.seed + episode, "success": truth.is_success,
                            "outcome": truth.outcome or "budget", "anomalous": anomalous,
                            "wall_s": time.perf_counter() - start})
    finally:
        engine.stop()
        if guard is not None:
            guard.close()
            detector.close()
        robot.disconnect()
    info = {"n_episodes": len(results), "pc_success": 100.0 * sum(r["success"] for r in results) / max(len(results), 1),
            "safety": guarded, "guard": guard.summary() if guard is not None else None, "episodes": results}
    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    (cfg.output_dir / "episodes_info.json").write_text(json.dumps(info, indent=2))
    return info
