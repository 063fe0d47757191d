"""Fault injection for the safety layer: a reach-kit layer whose detector, policy and processors can be
told to misbehave on the next call, and a check that a faulty step holds with a named reason and that the
nominal steps after it are judged and acted on normally (docs/decisions/0019-fail-safe-envelope.md)."""

import sys
import threading
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "safety"))

from reach_kit import LAYOUT, ReachEnv, ReachPolicy, lerobot_obs, make_policy, make_processors  # noqa: E402

from safety_layer.detector.debounce import NofMDebounce  # noqa: E402
from safety_layer.detector.scorer import AnomalyScorer  # noqa: E402
from safety_layer.layer import SafetyLayer  # noqa: E402
from safety_layer.layer_config import SafetyLayerConfig  # noqa: E402
from safety_layer.recovery.ladder import RecoveryConfig  # noqa: E402
from safety_layer.step_record import Decision  # noqa: E402

torch.set_num_threads(1)
WRIST = "observation.images.wrist"
BUDGET_PERIODS = 0.5  # 50 ms at the reach layout's 10 fps: a hang costs a test little


class Switch:
    """A fault to act out on the next call(s): `arm(kind, calls)`; a hang waits until `release()`."""

    def __init__(self):
        self.kind, self.calls, self.gate = None, 0, threading.Event()

    def arm(self, kind: str, calls: int = 1) -> None:
        self.kind, self.calls = kind, calls
        self.gate.clear()

    def take(self) -> str | None:
        if self.calls == 0:
            return None
        self.calls -= 1
        kind = self.kind
        if kind == "hang":
            self.gate.wait(10.0)
        return kind

    def release(self) -> None:
        self.gate.set()


class FaultScorer(AnomalyScorer):
    """Darkness of the wrist frame (a black occluder scores high), or the armed fault."""

    threshold = 0.9
    start_threshold = None
    state_keys = ()

    def __init__(self):
        self.switch = Switch()

    @property
    def camera_keys(self):
        return (WRIST,)

    @property
    def history_keys(self):
        return (WRIST,)

    def score_views(self, views):
        fault = None if self.switch.kind == "history" else self.switch.take()
        replies = {"raise": None, "none": None, "empty": {}, "nan": {WRIST: np.array([np.nan])},
                   "inf": {WRIST: np.array([np.inf])}, "text": {WRIST: "high"}, "two": {WRIST: np.ones(2)},
                   "list": [0.1]}
        if fault == "raise":
            raise RuntimeError("CUDA error: device-side assert")
        if fault in replies:
            return replies[fault]
        frames = views[WRIST]
        return {WRIST: (1.0 - frames.reshape(len(frames), -1).mean(axis=1) / 255.0).astype(np.float32)}

    def make_debouncer(self):
        return NofMDebounce(2, 2)

    def reset(self):
        """Darkness needs no history."""

    def observe(self, views):
        if self.switch.kind == "history" and self.switch.take():
            raise RuntimeError("history buffer corrupted")


class FaultPolicy(ReachPolicy):
    """The reach policy, or the armed fault on its next call."""

    def select_action(self, batch, **kwargs):
        action = super().select_action(batch)
        fault = self.switch.take()
        faults = {"nan": lambda a: a * np.nan, "inf": lambda a: a + np.inf, "huge": lambda a: a * 0 + 1e6,
                  "short": lambda a: a[:, :3], "batch": lambda a: torch.cat([a, a]), "numpy": lambda a: a.numpy(),
                  "int": lambda a: a.to(torch.int64), "empty": lambda a: a[:, :0]}
        if fault == "raise":
            raise RuntimeError("policy checkpoint and processor disagree")
        return faults[fault](action) if fault in faults else action


class FaultProcessor:
    """Wraps a processor pipeline; raises on the armed call."""

    def __init__(self, pipeline, switch: Switch):
        self.pipeline, self.switch = pipeline, switch

    def __call__(self, data):
        if self.switch.take() == "raise":
            raise KeyError("observation.state")
        return self.pipeline(data)

    def reset(self):
        self.pipeline.reset()


def make_fault_layer(**cfg) -> SafetyLayer:
    policy = make_policy()
    policy.__class__ = FaultPolicy
    policy.switch = Switch()
    pre, post = make_processors()
    pre, post = FaultProcessor(pre, Switch()), FaultProcessor(post, Switch())
    defaults = dict(layout=LAYOUT, frame_shape=[16, 16, 3], recovery=RecoveryConfig(er1_hold_s=1.0, max_resets=0),
                    detector_budget_periods=BUDGET_PERIODS, policy_budget_periods=BUDGET_PERIODS)
    layer = SafetyLayer.build(policy, pre, post, SafetyLayerConfig(**(defaults | cfg)), FaultScorer())
    return layer


class Episode:
    """A reach episode stepped by hand: `nominal()` steps on the env's own observation, `step(obs)` on a
    faulty one; both return the step's record."""

    def __init__(self, layer: SafetyLayer, seed: int = 0):
        self.layer, self.env = layer, ReachEnv()
        self.env_obs, _ = self.env.reset(seed=seed)
        layer.reset()

    def obs(self) -> dict:
        return lerobot_obs(self.env_obs)

    def step(self, obs) -> "object":
        action = self.layer.select_action(obs)
        assert isinstance(action, torch.Tensor) and action.shape == (1, 4) and torch.isfinite(action).all()
        self.env_obs, *_ = self.env.step(action[0].numpy())
        return self.layer.records[-1]

    def nominal(self):
        return self.step(self.obs())


def assert_in_envelope(record) -> None:
    executed = np.asarray(record.executed_action)
    assert np.all(np.abs(executed[:3]) <= 0.03 + 1e-7) and 0.0 <= executed[3] <= 1.0


def assert_hold(record, kind, detail: str) -> None:
    """The step held still (zero motion: fail-safe, never fail-open) and says why."""
    assert record.fail_safe == kind, (record.fail_safe, record.fail_safe_detail)
    assert detail in record.fail_safe_detail, record.fail_safe_detail
    assert record.decision == Decision.HOLD
    assert record.executed_action[:3] == [0.0, 0.0, 0.0]
    assert_in_envelope(record)


def assert_recovers(episode: Episode, steps: int = 3) -> None:
    """The next nominal frames are judged (scored) and the policy drives again."""
    for _ in range(steps):
        record = episode.nominal()
        assert record.fail_safe is None, (record.fail_safe, record.fail_safe_detail)
        assert record.decision == Decision.POLICY_ACTION and np.isfinite(record.score)
        assert_in_envelope(record)
