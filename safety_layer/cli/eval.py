"""`safety-eval`: lerobot-eval with the safety layer between policy and env, plus safety metrics.

    uv run safety-eval --policy.path=CKPT --env.type=bowl --eval.n_episodes=50 --seed=0 \
        --output_dir=OUT --safety=true --detector.path=DET --success_model.path=SM --anomalies=paper \
        [--layer.preset=NAME_OR_PATH] [--layer.detection_stride=2] [--layer.recovery.er1_hold_s=2.5] \
        [--workers=2]

Same flags and conventions as lerobot-eval (plugins registered, `preprocess_observation`, env and
policy processors), but each process steps one env, so the layer can judge each frame before its
action and Rerun gets one recording per episode. `--workers=N` runs N such processes at a time, with
the same per-episode results as one. `--safety=false` runs the same loop with detection
and recovery off (the gripper filter stays: it is part of executing the policy, as in the paper).
`--layer.<field>=VALUE` sets any field of the layer preset (`SafetyLayerConfig`, dotted for nested
ones). `--config_path` takes a YAML path or the name of a shipped eval recipe (bowl_nominal, ...).
The run itself is `safety_layer.evaluation.runner.eval_safety`.
"""

import dataclasses
import logging
import sys
import typing
from pathlib import Path

from lerobot.configs import parser
from lerobot.utils.import_utils import register_third_party_plugins

from safety_layer.configs import resolve_preset_path
from safety_layer.evaluation.config import SafetyEvalPipelineConfig, split_layer_overrides
from safety_layer.evaluation.runner import eval_safety
from safety_layer.layer_config import SafetyLayerConfig


@parser.wrap()
def _parse(cfg: SafetyEvalPipelineConfig) -> SafetyEvalPipelineConfig:
    return cfg


def parse_config(argv: list[str] | None = None) -> SafetyEvalPipelineConfig:
    """Parses the arguments (default: sys.argv) the way lerobot-eval does (including `--policy.path`),
    with the `--layer.<field>` arguments gathered into `layer.overrides`."""
    argv = sys.argv[1:] if argv is None else argv
    overrides, rest = split_layer_overrides(argv)
    rest = [_shipped_config_path(arg) for arg in rest]
    saved, sys.argv = sys.argv, [sys.argv[0], *rest]  # lerobot's parser reads sys.argv
    try:
        cfg = _parse()
    except SystemExit:
        if "--help" in rest or "-h" in rest:
            print("\nThe layer preset's fields, each settable as --layer.<field>=VALUE:\n  " +
                  "\n  ".join(layer_flags(SafetyLayerConfig)))
        raise
    finally:
        sys.argv = saved
    cfg.layer.overrides = [*cfg.layer.overrides, *overrides]
    return cfg


def layer_flags(config_class: type, prefix: str = "--layer.") -> list[str]:
    """`--layer.<field> (type)` for every leaf field of the layer's config, nested ones dotted."""
    flags = []
    hints = typing.get_type_hints(config_class)
    for f in dataclasses.fields(config_class):
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            flags += layer_flags(kind, f"{prefix}{f.name}.")
        else:
            flags.append(f"{prefix}{f.name} ({kind.__name__ if isinstance(kind, type) else kind})")
    return flags


def _shipped_config_path(arg: str) -> str:
    """`--config_path=NAME` of a shipped eval recipe -> its path; any other argument as it is."""
    if not arg.startswith("--config_path="):
        return arg
    return f"--config_path={resolve_preset_path('eval', arg.split('=', 1)[1])}"


def check_policy_path(argv: list[str]) -> None:
    """Fails with the fix when `--policy.path` names a local path that holds no saved policy. Left to
    lerobot, a missing directory reads as an invalid Hub repo id, and a training run's directory as a
    bare missing config.json. A Hub id ("user/name", which does not exist locally) is left to lerobot."""
    values = [arg.split("=", 1)[1] for arg in argv if arg.startswith("--policy.path=")]
    if not values:
        return
    raw = values[-1]
    path = Path(raw).expanduser()
    if (path / "config.json").is_file():
        return
    if path.is_dir():
        last = path / "checkpoints" / "last" / "pretrained_model"
        saved = [last] if (last / "config.json").is_file() else [
            config.parent for config in sorted(path.glob("**/pretrained_model/config.json"))]
        hint = (f"; a training run keeps it under checkpoints/, e.g. --policy.path={saved[-1]}" if saved
                else "; pass a `pretrained_model` directory written by lerobot-train")
        raise SystemExit(f"--policy.path={path}: no config.json in this directory{hint}")
    if raw.startswith(("/", ".", "~")) or raw.count("/") != 1:
        raise SystemExit(f"--policy.path={path}: no such directory (and not a Hub repo id `user/name`)")


def main() -> None:
    logging.basicConfig(level=logging.INFO)
    register_third_party_plugins()
    check_policy_path(sys.argv[1:])
    eval_safety(parse_config())


if __name__ == "__main__":
    main()
