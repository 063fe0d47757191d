"""eval_safety: runs one condition's episodes (in this process, or in `--workers` worker processes) and
writes OUT/eval_info.json (lerobot's `overall`/`per_episode` keys plus `safety`), OUT/tables.md,
OUT/rerun/episode_NNN.rrd and, with --videos=true, OUT/videos/."""

import json
import logging
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from lerobot.envs.factory import make_env, make_env_pre_post_processors
from lerobot.envs.utils import close_envs
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.utils.io_utils import write_video
from lerobot.utils.random_utils import set_seed
from tqdm import trange

from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.evaluation.config import SafetyEvalPipelineConfig
from safety_layer.evaluation.episode_feed import EpisodeFeed
from safety_layer.evaluation.metrics import StageCounts, safety_metrics
from safety_layer.evaluation.preset import resolve_preset
from safety_layer.evaluation.rollout import run_episode
from safety_layer.evaluation.stats import wilson_interval
from safety_layer.evaluation.tables import markdown_tables
from safety_layer.layer import SafetyLayer
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.recovery.ladder import RECOVERY_STAGES
from safety_layer.recovery.success_model import SuccessModel
from safety_layer.rerun_log import EpisodeRecorder


def layer_config(cfg: SafetyEvalPipelineConfig) -> SafetyLayerConfig:
    """The layer's config: the preset with `--layer.*` overrides, detection as `--safety` says."""
    layer_cfg = resolve_preset(cfg.env.type, cfg.layer.preset, cfg.policy.type, cfg.layer.overrides)
    layer_cfg.detection = cfg.safety
    return layer_cfg


def load_safety_artifacts(cfg: SafetyEvalPipelineConfig, layer_cfg: SafetyLayerConfig,
                          detector: AnomalyScorer | None = None) -> tuple[AnomalyScorer | None, SuccessModel | None]:
    """The detector (`detector` if given, else `--detector.path` at `--detector.threshold`) and the
    success model the layer needs; (None, None) with `--safety=false`."""
    if not cfg.safety:
        return None, None
    if detector is None:
        from safety_layer.detector import load_detector
        from safety_layer.detector.worker import DetectorProcess

        if cfg.detector.path is None:
            raise ValueError("--safety=true needs --detector.path=DIR (train one with safety-train-detector)")
        if cfg.detector.process:
            # Its calls end at the layer's budget, so a late score is drained rather than waited for.
            detector = DetectorProcess(cfg.detector.path, cfg.detector.threshold,
                                       call_timeout_s=layer_cfg.detector_budget_periods / layer_cfg.layout.fps)
        else:
            detector = load_detector(cfg.detector.path)
            if cfg.detector.threshold is not None:
                detector.use_threshold(cfg.detector.threshold)
    if cfg.success_model.path is not None:
        return detector, SuccessModel.load(cfg.success_model.path)
    if layer_cfg.recovery.max_resets > 0:
        raise ValueError("--safety=true with ER3 needs --success_model.path=DIR (fit one with "
                         "safety-fit-success-model), or a preset with recovery.max_resets: 0")
    return detector, None


@dataclass
class EpisodeResult:
    """One episode's per-episode metrics, what it added to the ladder's counters (None without a
    ladder), its video's path if it wrote one, and the env's step budget."""

    metrics: dict
    counts: StageCounts | None
    video_path: str | None
    max_episode_steps: int


class Condition:
    """One condition's env, policy and layer (with its own detector), built once per process; runs
    episodes by index, each from seed `cfg.seed + index`, so which process runs it does not matter.
    `feed`: told each episode's seed and each frame's label (a benchmark's oracle or blind scorer)."""

    def __init__(self, cfg: SafetyEvalPipelineConfig, detector: AnomalyScorer | None = None,
                 feed: EpisodeFeed | None = None):
        self.cfg, self.feed = cfg, feed
        set_seed(cfg.seed)
        layer_cfg = layer_config(cfg)
        self._owns_detector = detector is None
        self.detector, success_model = load_safety_artifacts(cfg, layer_cfg, detector)
        # Every artifact is validated before the env and policy are built, not at its first use: a worker
        # process's detector answers its first question only once it has loaded (and checked) the artifact.
        if self.detector is not None:
            self.detector.threshold  # noqa: B018 - raises the loader's ArtifactError, naming the file and field
        if success_model is not None:
            layout = layer_cfg.layout
            success_model.check_fits(layout.ee_pos_state_indices, layout.workspace_low, layout.workspace_high)
        self.envs = make_env(cfg.env, n_envs=1, use_async_envs=False, trust_remote_code=cfg.trust_remote_code)
        self.env = next(iter(next(iter(self.envs.values())).values()))
        self.max_steps = int(self.env.call("_max_episode_steps")[0])
        layer_cfg.max_episode_steps = self.max_steps

        policy = make_policy(cfg=cfg.policy, env_cfg=cfg.env, rename_map=cfg.rename_map)
        policy.eval()
        preprocessor, postprocessor = make_pre_post_processors(
            policy_cfg=cfg.policy, pretrained_path=cfg.policy.pretrained_path,
            preprocessor_overrides={"device_processor": {"device": str(policy.config.device)},
                                    "rename_observations_processor": {"rename_map": cfg.rename_map}})
        self.env_processors = make_env_pre_post_processors(env_cfg=cfg.env, policy_cfg=cfg.policy)
        self.layer = SafetyLayer.build(policy, preprocessor, postprocessor, layer_cfg, self.detector, success_model)
        self.action_names = [str(i) for i in range(layer_cfg.layout.action_dim)]

    def run(self, ep: int, params: dict | None = None) -> EpisodeResult:
        """Episode `ep`; `params` go to the feed (what a benchmark measured for this episode)."""
        cfg, output_dir, ladder = self.cfg, Path(self.cfg.output_dir), self.layer.monitor.ladder
        recorder = (EpisodeRecorder(output_dir / "rerun" / f"episode_{ep:03d}.rrd",
                                    [k for k in cfg.env.features_map.values() if "image" in k], self.action_names,
                                    localizer=self.detector)
                    if cfg.rerun else None)
        frames = [] if cfg.videos and ep < cfg.max_videos else None
        if cfg.paired_episodes:
            set_seed(cfg.seed + ep)
        cleared0 = dict(ladder.cleared) if ladder else {}
        if self.feed is not None:
            self.feed.begin_episode(cfg.seed + ep, params or {})
        with torch.no_grad():
            metrics = run_episode(self.env, self.layer, *self.env_processors, cfg.seed + ep, self.max_steps,
                                  recorder, frames, env_type=cfg.env.type, feed=self.feed)
        if recorder is not None:
            recorder.close()
            metrics["rrd_path"] = str(recorder.path)
        video_path = None
        if frames:
            path = output_dir / "videos" / f"eval_episode_{ep}.mp4"
            path.parent.mkdir(parents=True, exist_ok=True)
            write_video(str(path), np.stack(frames), fps=cfg.env.fps)
            video_path = str(path)
        counts = StageCounts.from_names(metrics["stage_attempts"], {
            s.name: ladder.cleared[s] - cleared0[s] for s in RECOVERY_STAGES}) if ladder else None
        return EpisodeResult({"episode_ix": ep, **metrics}, counts, video_path, self.max_steps)

    def close(self) -> None:
        self.layer.close()
        if self._owns_detector and self.detector is not None:  # a DetectorProcess's worker
            self.detector.close()
        close_envs(self.envs)


def _run_here(cfg: SafetyEvalPipelineConfig, detector: AnomalyScorer | None) -> Iterator[EpisodeResult]:
    condition = Condition(cfg, detector)
    try:
        for ep in trange(cfg.eval.n_episodes, desc="safety-eval episodes"):
            yield condition.run(ep)
    finally:
        condition.close()


def eval_safety(cfg: SafetyEvalPipelineConfig, detector: AnomalyScorer | None = None) -> dict:
    """Runs the evaluation; `detector` overrides `--detector.path` with a scorer built in code (with
    `--workers=1` only: each worker process builds its own from the config)."""
    output_dir = Path(cfg.output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    if cfg.anomalies is not None:
        if "anomalies" not in {f.name for f in fields(cfg.env)}:
            raise ValueError(f"--anomalies={cfg.anomalies} needs an env config with an `anomalies` field; "
                             f"env type {cfg.env.type!r} has none")
        cfg.env.anomalies = cfg.anomalies
    if cfg.eval.batch_size != 1:
        logging.warning("safety-eval runs one env per process (the layer judges one env's frames); "
                        "eval.batch_size=%d is ignored, --workers=N runs N episodes at a time", cfg.eval.batch_size)
    if cfg.workers < 1:
        raise ValueError(f"--workers={cfg.workers}: must be >= 1 (1 runs the episodes in this process)")
    workers = min(cfg.workers, cfg.eval.n_episodes)
    layer_cfg = layer_config(cfg)
    start = time.perf_counter()
    if workers == 1:
        results = list(_run_here(cfg, detector))
    else:
        from safety_layer.evaluation.workers import run_in_workers

        if detector is not None:
            raise ValueError(f"--workers={cfg.workers} with a detector object passed to eval_safety: each "
                             "worker builds its own detector from --detector.path; pass workers=1 to use "
                             "this one, or --detector.path=DIR")
        if not cfg.paired_episodes:
            raise ValueError(f"--workers={cfg.workers} needs --paired_episodes=true: seeded once per process, "
                             "an episode's policy noise would depend on which episodes its worker ran before it")
        results = run_in_workers(cfg, workers)
    eval_s = time.perf_counter() - start
    layer_cfg.max_episode_steps = results[0].max_episode_steps
    info = _eval_info(cfg, layer_cfg, results, eval_s)
    (output_dir / "eval_info.json").write_text(json.dumps(info, indent=2))
    (output_dir / "tables.md").write_text(markdown_tables([info]))
    logging.info("pc_success %.1f%% over %d episodes -> %s", info["overall"]["pc_success"], len(results), output_dir)
    return info


def _eval_info(cfg: SafetyEvalPipelineConfig, layer_cfg: SafetyLayerConfig, results: list[EpisodeResult],
               eval_s: float) -> dict:
    """eval_info.json's content from the episodes' results, in episode order."""
    episodes = [r.metrics for r in results]
    counts = [r.counts for r in results if r.counts is not None]
    n = len(episodes)
    n_success = sum(e["success"] for e in episodes)
    return {
        "overall": {
            "avg_sum_reward": float(np.mean([e["sum_reward"] for e in episodes])),
            "avg_max_reward": float(np.mean([e["max_reward"] for e in episodes])),
            "pc_success": 100.0 * n_success / n, "pc_success_ci95": [100.0 * b for b in wilson_interval(n_success, n)],
            # eval_ep_s: wall time per episode, so with --workers=N about 1/N of one episode's time.
            "n_episodes": n, "eval_s": eval_s, "eval_ep_s": eval_s / n, "workers": min(cfg.workers, n),
            "video_paths": [r.video_path for r in results if r.video_path],
        },
        "per_episode": episodes,
        "safety": {"enabled": cfg.safety, "anomalies": cfg.anomalies, "env_type": cfg.env.type,
                   "policy_type": cfg.policy.type, "paired_episodes": cfg.paired_episodes,
                   "layer_config": asdict(layer_cfg),
                   **safety_metrics(episodes, StageCounts.total(counts) if counts else None)},
    }
