"""safety-rollout: lerobot-rollout with the safety layer between the strategy and the robot.

    python -m safety_layer.rollout --robot.type=bowl_sim --policy.path=CKPT --strategy.type=base \
        --fps=30 --duration=60 --safety.detector.path=DET --safety.success_model.path=SM \
        [--safety.preset=NAME_OR_PATH] [--layer.<field>=VALUE] [--display_data=true]

It takes every lerobot-rollout flag (any --strategy.type, --inference.type, --dataset.*, --teleop.*)
plus --safety.* and --layer.<field>; docs/rollout.md has the full walk-through.
"""

import logging
import sys

from lerobot.configs import parser
from lerobot.rollout import build_rollout_context, create_strategy
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot.utils.keyboard_input import create_key_listener
from lerobot.utils.process import ProcessSignalHandler
from lerobot.utils.utils import init_logging
from lerobot.utils.visualization_utils import init_visualization, shutdown_visualization

from safety_layer.cli.eval import check_policy_path
from safety_layer.evaluation.config import split_layer_overrides
from safety_layer.rollout.build import install_guard, layer_config, load_artifacts
from safety_layer.rollout.config import SafetyRolloutConfig

logger = logging.getLogger(__name__)


@parser.wrap()
def _parse(cfg: SafetyRolloutConfig) -> SafetyRolloutConfig:
    return cfg


def parse_with(parse, argv: list[str] | None = None):
    """`parse` (a `parser.wrap()`ped function returning its config) on `argv` (default sys.argv): lerobot's
    parsing with --policy.path, the --layer.<field> arguments gathered into `layer_overrides`."""
    argv = sys.argv[1:] if argv is None else argv
    overrides, rest = split_layer_overrides(argv)
    saved, sys.argv = sys.argv, [sys.argv[0], *rest]  # lerobot's parser reads sys.argv
    try:
        cfg = parse()
    finally:
        sys.argv = saved
    cfg.layer_overrides = [*cfg.layer_overrides, *overrides]
    return cfg


def parse_config(argv: list[str] | None = None) -> SafetyRolloutConfig:
    return parse_with(_parse, argv)


def rollout(cfg: SafetyRolloutConfig) -> None:
    """lerobot-rollout's `rollout`, with the guard installed into the context before the strategy runs."""
    guarded = cfg.safety.enabled
    detector = guard = listener = strategy = ctx = None
    if guarded:  # a bad preset or artifact fails here, before the robot is connected
        layer_cfg = layer_config(cfg)
        detector, success_model = load_artifacts(cfg, layer_cfg)
    try:
        if cfg.display_data:
            init_visualization(cfg.display_mode, session_name="rollout", ip=cfg.display_ip, port=cfg.display_port)
        shutdown_event = ProcessSignalHandler(use_threads=True, display_pid=False).shutdown_event
        ctx = build_rollout_context(cfg, shutdown_event)
        if guarded:
            guard = install_guard(ctx, layer_cfg, detector, success_model, cfg)
            ack_key = cfg.safety.ack_key
            listener = create_key_listener(lambda key: key == ack_key and guard.request_ack(f"key '{ack_key}'"),
                                           controls_help=f"'{ack_key}' acknowledges a safety stop")
        strategy = create_strategy(cfg.strategy)
        logger.info("Rollout strategy: %s, safety layer %s", cfg.strategy.type, "on" if guarded else "off")
        strategy.setup(ctx)
        strategy.run(ctx)
    except KeyboardInterrupt:
        logger.info("Interrupted by user")
    finally:
        if strategy is not None:
            strategy.teardown(ctx)
        elif ctx is not None:  # the guard could not be installed on this robot
            ctx.hardware.robot_wrapper.inner.disconnect()
        if listener is not None:
            listener.stop()
        if guard is not None:
            logger.info("Safety layer: %s", guard.summary())
            guard.close()
        if detector is not None:
            detector.close()
        if cfg.display_data:
            shutdown_visualization(cfg.display_mode)
    logger.info("Rollout finished")


def main() -> None:
    init_logging()
    register_third_party_plugins()
    check_policy_path(sys.argv[1:])
    rollout(parse_config())
