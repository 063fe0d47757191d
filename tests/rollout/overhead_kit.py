"""The layer's per-tick cost inside LeRobot's rollout loop, measured side by side on the same ticks: the
loop of LeRobot's base strategy (read, policy through the inference engine, send) on a context LeRobot
builds, with and without the guard installed."""

import time
from threading import Event

import numpy as np
from lerobot.rollout import build_rollout_context
from lerobot.utils.constants import OBS_STR
from lerobot.utils.feature_utils import build_dataset_frame

from safety_layer.rollout.build import install_guard, layer_config
from safety_layer.rollout.cli import parse_config


def rollout_args(policy, ticks_fps: int = 30) -> list[str]:
    from rollout_kit import IMAGE_SIZE

    return ["--robot.type=bowl_sim", f"--robot.image_size={IMAGE_SIZE}", "--robot.seed=3", f"--fps={ticks_fps}",
            "--strategy.type=base", f"--policy.path={policy}", "--play_sounds=false",
            "--layer.recovery.max_resets=0", f"--layer.frame_shape=[{IMAGE_SIZE},{IMAGE_SIZE},3]"]


def measure(argv: list[str], detector, ticks: int, guarded: bool) -> dict:
    """Per tick (ms): the whole tick, the policy's inference, the guard's added time; and the ticks
    the guard made late by more than one control period. Ticks run back to back (no sleep)."""
    cfg = parse_config(argv)
    ctx = build_rollout_context(cfg, Event())
    guard = install_guard(ctx, layer_config(cfg), detector, None, cfg) if guarded else None
    robot, engine = ctx.hardware.robot_wrapper, ctx.policy.inference
    period = 1.0 / cfg.fps
    engine.reset()
    engine.start()
    tick_s, policy_s, guard_s = [], [], []
    try:
        for _ in range(ticks):
            start = time.perf_counter()
            before = guard.guard_s if guard else 0.0
            observation = robot.get_observation()
            frame = build_dataset_frame(ctx.data.dataset_features,
                                        ctx.processors.robot_observation_processor(observation), prefix=OBS_STR)
            policy_start = time.perf_counter()
            action = engine.get_action(frame)
            policy_s.append(time.perf_counter() - policy_start)
            robot.send_action({k: float(action[i]) for i, k in enumerate(ctx.data.ordered_action_keys)})
            tick_s.append(time.perf_counter() - start)
            guard_s.append((guard.guard_s if guard else 0.0) - before)
    finally:
        engine.stop()
        if guard is not None:
            guard.close()
        robot.inner.disconnect()
    tick, policy, added = (np.asarray(x) * 1e3 for x in (tick_s, policy_s, guard_s))
    return {"ticks": ticks, "tick_ms": float(tick.mean()), "policy_ms": float(policy.mean()),
            "guard_ms": float(added.mean()), "guard_ms_median": float(np.median(added)),
            "guard_ms_p95": float(np.percentile(added, 95)),
            # the same ticks without the guard's share: what the loop would have taken without it
            "ratio_same_ticks": float(tick.sum() / (tick - added).sum()),
            # overran their period by more than a period, and would not have without the guard's share
            "late_by_guard": int(np.sum((tick > 2e3 * period) & (tick - added <= 2e3 * period))),
            "outcomes": dict(guard.outcomes) if guard else {}}
