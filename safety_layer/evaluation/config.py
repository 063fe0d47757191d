"""SafetyEvalPipelineConfig: lerobot-eval's config plus the safety layer's artifacts, preset and outputs."""

from dataclasses import dataclass, field
from pathlib import Path

from lerobot.configs.eval import EvalPipelineConfig

# The prefix of the command-line arguments that set the layer's config (`--layer.preset=...`,
# `--layer.<SafetyLayerConfig field>=VALUE`).
LAYER_PREFIX = "--layer."


@dataclass
class ArtifactPath:
    path: Path | None = None


@dataclass
class DetectorArtifact(ArtifactPath):
    # An operating point stored with the detector ("conformal", "conformal_rollout", "max_f1") or a
    # score; None = its default.
    threshold: str | None = None
    # Score in a worker process (`DetectorProcess`, docs/decisions/0005-detector-worker-process.md), so
    # scoring and the policy do not take turns at Python's GIL; false scores on a thread of this process.
    process: bool = True


@dataclass
class LayerArgs:
    # The layer preset (robot layout, gripper filter, ladder, detection settings): a YAML path or the name
    # of a shipped one (bowl, bowl_octo). Default: the shipped <env.type>_<policy.type> if there is one,
    # else <env.type>.
    preset: str | None = None
    # Overrides of the preset's fields, as draccus arguments ("--detection_stride=2",
    # "--recovery.er1_hold_s=2.5"). On the command line give them as --layer.<field>=VALUE, e.g.
    # --layer.detection_stride=2 --layer.recovery.er1_hold_s=2.5; safety-eval gathers them here.
    overrides: list[str] = field(default_factory=list)


@dataclass
class SafetyEvalPipelineConfig(EvalPipelineConfig):
    # Detection and recovery on (needs --detector.path, and --success_model.path for ER3).
    safety: bool = False
    # A detector directory written by safety-train-detector (one camera, or several with --camera_keys).
    detector: DetectorArtifact = field(default_factory=DetectorArtifact)
    # A success_model.json (or its directory) written by safety-fit-success-model.
    success_model: ArtifactPath = field(default_factory=ArtifactPath)
    # Anomaly suite passed to the env config's `anomalies` field (None: nominal episodes).
    anomalies: str | None = None
    # The layer's config: a preset and overrides of its fields.
    layer: LayerArgs = field(default_factory=LayerArgs)
    # Reseed torch, numpy and random with each episode's seed (--seed + episode index, the env's seed too)
    # at its start (docs/decisions/0010-paired-episodes.md). A stochastic policy (octo's diffusion head)
    # then replays an episode the same whatever ran before it, so conditions pair episode by episode:
    # with and without the layer, an episode only differs from the layer's first intervention on. False
    # seeds once, as lerobot-eval does: an episode that takes one more policy step then shifts every
    # later one's noise. Deterministic policies (ACT) give the same results either way.
    paired_episodes: bool = True
    # Worker processes that run the episodes, each with its own env, policy, layer and detector, one torch
    # thread each (clamped to the episode count). Results do not depend on it: episode i runs from seed
    # --seed + i whichever worker runs it. 1 (the default) runs them in this process, which the layer's
    # timing measurements assume (a quiet machine); a benchmark should use the number of cores.
    workers: int = 1
    # Write OUT/videos/eval_episode_N.mp4 for the first max_videos episodes.
    videos: bool = False
    max_videos: int = 10
    # Write one Rerun recording per episode to OUT/rerun/episode_NNN.rrd.
    rerun: bool = True


def split_layer_overrides(argv: list[str]) -> tuple[list[str], list[str]]:
    """(the `--layer.<field>=VALUE` arguments as draccus arguments onto the preset, the other arguments);
    `--layer.preset` and `--layer.overrides` stay with the others, as fields of `LayerArgs`."""
    overrides, rest = [], []
    args = iter(argv)
    for arg in args:
        name = arg[len(LAYER_PREFIX):].split("=", 1)[0] if arg.startswith(LAYER_PREFIX) else None
        if name is None or name in ("preset", "overrides"):
            rest.append(arg)
            continue
        overrides.append("--" + arg[len(LAYER_PREFIX):])
        if "=" not in arg:  # --layer.field VALUE
            overrides.append(next(args, ""))
    return overrides, rest
