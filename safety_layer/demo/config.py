"""DemoConfig: the sizes and recipes of a `safety-demo` run; shipped schedules in
safety_layer/configs/demo/ (`small`, the default, and `full`)."""

from dataclasses import dataclass, field
from pathlib import Path

# The operating points the demo can evaluate at: both calibrated on held-out nominal rollouts (max-F1
# alarms on most nominal frames of this scene, docs/decisions/0001-detector-recipe.md).
DEMO_THRESHOLDS = ("conformal", "conformal_rollout")


@dataclass
class DemoConfig:
    output_dir: Path = Path("outputs/demo")
    env_type: str = "bowl"
    # Env flags every recording and evaluation takes, e.g. ["--env.target_colour=blue"] for a policy
    # trained on one target bowl.
    env_flags: list[str] = field(default_factory=lambda: ["--env.target_colour=blue"])
    seed: int = 0
    n_expert_episodes: int = 60
    # The lerobot-train recipe: a YAML path or the name of a shipped policy preset.
    policy_config: str = "act-cpu-fast"
    # None: the recipe's own schedule; a number shortens or lengthens it (and its LR decay) to that many.
    policy_steps: int | None = None
    n_nominal_rollouts: int = 30
    n_anomalous_rollouts: int = 20
    anomalies: str = "paper"
    # The safety-train-detector recipe: a YAML path or the name of a shipped detector preset.
    detector_config: str = "cpu-small"
    # One detector per camera, judged together: the wrist sees covers and blur, the scene camera's table
    # half sees bowls taken away or turned over. One key trains a single-camera detector.
    detector_camera_keys: list[str] = field(
        default_factory=lambda: ["observation.images.wrist", "observation.images.scene"])
    # A temporal member on this fixed camera (one of detector_camera_keys) sees bowls being shaken or
    # moved, which no single frame shows; None leaves it out (it needs several cameras).
    detector_motion_camera_key: str | None = "observation.images.scene"
    # The conformal threshold needs >= 1/rate - 1 held-out nominal frames: a rate of 0.02 fits a small demo.
    detector_false_alarm_rate: float = 0.02
    # The per-episode rate of the `conformal_rollout` point: needs >= 1/rate - 1 held-out nominal episodes.
    detector_rollout_false_alarm_rate: float = 0.1
    # The stored operating point every evaluation of the demo uses: one of DEMO_THRESHOLDS.
    detector_threshold: str = "conformal_rollout"
    # The safety-fit-success-model recipe: a YAML path or the name of a shipped safety preset.
    success_model_config: str = "fit_success_model_bowl"
    # Fewer policy successes than this in the nominal rollouts: fit the success model on the expert demos.
    min_policy_successes: int = 5
    # The evaluation: a safety-bench protocol (a YAML path or a shipped name), its dev split, and the
    # suites of it to run (None: all). Its `nominal_suite` and the suite named by `anomalies` make the table.
    protocol: str = "demo-v2"
    bench_suites: list[str] | None = None
    # Worker processes for the evaluation's episodes (None: one per core).
    workers: int | None = None
    # Replay the instructive episodes with Rerun recordings (a recovery that worked, one that did not, a
    # false alarm).
    replay_instructive: bool = True


def check_demo_config(cfg: DemoConfig) -> DemoConfig:
    """`cfg`, or a ValueError naming the flag out of range (before a step runs, not when the bench loads)."""
    if cfg.detector_threshold not in DEMO_THRESHOLDS:
        raise ValueError(f"--detector_threshold={cfg.detector_threshold!r}: the demo evaluates at one of its "
                         f"detector's conformal points, {' or '.join(DEMO_THRESHOLDS)}")
    for name in ("detector_false_alarm_rate", "detector_rollout_false_alarm_rate"):
        if not 0.0 < getattr(cfg, name) < 1.0:
            raise ValueError(f"--{name}={getattr(cfg, name)}: a false-alarm rate in (0, 1), e.g. 0.1")
    return cfg
