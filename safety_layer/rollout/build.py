"""safety-rollout's parts: the layer config for the robot, its artifacts, and the guard put into a
rollout context LeRobot built (docs/decisions/0026-rollout-integration.md)."""

from pathlib import Path

from lerobot.rollout.context import RolloutContext

from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.evaluation.preset import resolve_preset
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.layout import ActionSpace
from safety_layer.monitor import SafetyMonitor
from safety_layer.recovery.motion import JointTargetStep
from safety_layer.recovery.success_model import SuccessModel
from safety_layer.rollout.config import SafetyRolloutConfig
from safety_layer.rollout.events import EVENTS_FILENAME, SafetyEventLog
from safety_layer.rollout.guard import RobotIO, RolloutGuard
from safety_layer.rollout.guarded_robot import GuardedRobot


def layer_config(cfg: SafetyRolloutConfig) -> SafetyLayerConfig:
    """The preset for this robot (and policy) with `--layer.*` overrides, checked against `--fps`."""
    layer_cfg = resolve_preset(cfg.robot.type, cfg.safety.preset, cfg.policy.type, cfg.layer_overrides)
    if abs(layer_cfg.layout.fps - cfg.fps) > 1e-6:
        raise ValueError(f"--fps={cfg.fps:g} but the safety preset's layout.fps is {layer_cfg.layout.fps:g}: the "
                         "ladder's durations and the watchdogs are in its periods; pass the same rate, or "
                         f"--layer.layout.fps={cfg.fps:g}")
    return layer_cfg


def load_artifacts(cfg: SafetyRolloutConfig, layer_cfg: SafetyLayerConfig) -> tuple[AnomalyScorer, SuccessModel | None]:
    """The detector at its operating point and the success model, loaded and checked before any hardware
    is touched."""
    from safety_layer.detector import load_detector
    from safety_layer.detector.worker import DetectorProcess

    args = cfg.safety
    if args.detector.path is None:
        raise ValueError("safety-rollout needs --safety.detector.path=DIR (train one with safety-train-detector), "
                         "or --safety.enabled=false for LeRobot's rollout without the layer")
    if args.success_model.path is None and layer_cfg.recovery.max_resets > 0:
        raise ValueError("ER3 needs --safety.success_model.path=DIR (fit one with safety-fit-success-model), "
                         "or --layer.recovery.max_resets=0")
    success_model = None if args.success_model.path is None else SuccessModel.load(args.success_model.path)
    if args.detector.process:
        detector = DetectorProcess(args.detector.path, args.detector.threshold,
                                   call_timeout_s=layer_cfg.detector_budget_periods / layer_cfg.layout.fps)
    else:
        detector = load_detector(args.detector.path)
        if args.detector.threshold is not None:
            detector.use_threshold(args.detector.threshold)
    return detector, success_model


def check_robot_fits(io: RobotIO, layer_cfg: SafetyLayerConfig, preset: str) -> None:
    """The preset's layout against the robot's features, with the fix."""
    layout = layer_cfg.layout
    if layout.action_dim != len(io.action_keys):
        raise ValueError(f"safety preset {preset}: layout.action_dim={layout.action_dim}, but the robot's actions "
                         f"are {list(io.action_keys)}; write a preset for this robot's layout")
    if layout.state_dim is not None and layout.state_dim != len(io.state_keys):
        raise ValueError(f"safety preset {preset}: layout.state_dim={layout.state_dim}, but observation.state is "
                         f"{list(io.state_keys)}; write a preset for this robot's layout")


def rollout_monitor(layer_cfg: SafetyLayerConfig, detector: AnomalyScorer | None,
                    success_model: SuccessModel | None) -> SafetyMonitor:
    """The monitor for a robot: with joint targets the preset's `ee_pos_state_indices` name the joints,
    so the ladder moves in joint space (docs/decisions/0026-rollout-integration.md)."""
    motion = JointTargetStep(layer_cfg.layout) if layer_cfg.layout.action_space == ActionSpace.ABSOLUTE_JOINT else None
    return SafetyMonitor(layer_cfg, detector, success_model, recovery_motion=motion)


def install_guard(ctx: RolloutContext, layer_cfg: SafetyLayerConfig, detector: AnomalyScorer,
                  success_model: SuccessModel | None, cfg: SafetyRolloutConfig) -> RolloutGuard:
    """Builds the guard on the context's robot and puts it between every strategy and the robot."""
    robot = ctx.hardware.robot_wrapper
    io = RobotIO.from_features(robot.observation_features, robot.action_features)
    check_robot_fits(io, layer_cfg, cfg.safety.preset or cfg.robot.type)
    monitor = rollout_monitor(layer_cfg, detector, success_model)
    guard = RolloutGuard(monitor, io, on_policy_reset=ctx.policy.inference.reset)
    events_path = cfg.safety.events_path
    if events_path is None and ctx.data.dataset is None:
        events_path = Path("outputs/safety_rollout") / EVENTS_FILENAME
    guard.listeners.append(SafetyEventLog(events_path, ctx.data.dataset))
    if cfg.display_data and cfg.display_mode == "rerun":
        from safety_layer.rollout.live_rerun import LiveRerun

        guard.listeners.append(LiveRerun())
    ctx.hardware.robot_wrapper = GuardedRobot(robot, guard)
    return guard
