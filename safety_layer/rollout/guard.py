"""RolloutGuard: the safety monitor on a robot's own I/O, one judged decision per control tick.

It sits where every rollout strategy's action reaches the robot (`GuardedRobot`), so it sees whatever
the strategy sends, policy, interpolated or teleoperated, and decides what is executed. Each tick's
observation is judged on a worker thread while the strategy's inference engine computes its action,
so the judging overlaps the policy as `SafetyLayer` does (docs/decisions/0026-rollout-integration.md).
After the ladder gives up it holds until `acknowledge()` (an operator), as a protective stop asks
(docs/decisions/0020-hold-until-reset.md).
"""

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from safety_layer.monitor import NoSafeHoldError, SafetyMonitor
from safety_layer.recovery.ladder import Stage
from safety_layer.step_record import StepRecord

logger = logging.getLogger(__name__)

STATE_KEY = "observation.state"
IMAGE_PREFIX = "observation.images."


@dataclass(frozen=True)
class RobotIO:
    """How a robot's flat observation and action dicts map to the layer's vectors: the state's motor
    keys in `observation.state` order, the cameras, and the action keys in action order (the preset's
    layout indexes these orders)."""

    state_keys: tuple[str, ...]
    camera_keys: tuple[str, ...]
    action_keys: tuple[str, ...]

    @classmethod
    def from_features(cls, observation_features: dict, action_features: dict) -> "RobotIO":
        """LeRobot's own order: the joint-position and velocity features form the state (as
        `build_rollout_context` builds `observation.state`), tuple-shaped ones are cameras."""
        return cls(state_keys=tuple(k for k, v in observation_features.items()
                                    if not isinstance(v, tuple) and k.endswith((".pos", ".vel"))),
                   camera_keys=tuple(k for k, v in observation_features.items() if isinstance(v, tuple)),
                   action_keys=tuple(action_features))

    def observation(self, raw: dict) -> dict:
        """The raw robot observation as a LeRobot batch of one: state (1, S) float32, images (1, H, W, 3).
        A missing key is left out, for the monitor to hold on with its name."""
        batch = {}
        if all(k in raw for k in self.state_keys):
            batch[STATE_KEY] = torch.tensor([[float(raw[k]) for k in self.state_keys]], dtype=torch.float32)
        for cam in self.camera_keys:
            if cam in raw:
                batch[IMAGE_PREFIX + cam] = torch.from_numpy(np.ascontiguousarray(raw[cam]))[None]
        return batch

    def action_vector(self, action: dict) -> torch.Tensor | None:
        """(1, A) float32, or None when a key is missing or a value is not a number (the monitor holds)."""
        try:
            return torch.tensor([[float(action[k]) for k in self.action_keys]], dtype=torch.float32)
        except (KeyError, TypeError, ValueError):
            return None

    def action_dict(self, action: torch.Tensor) -> dict[str, float]:
        return {k: float(v) for k, v in zip(self.action_keys, action.reshape(-1).tolist(), strict=True)}


class GuardListener(Protocol):
    """Told of every decided tick and of each event an operator must see (a give-up, an acknowledgement)."""

    def step(self, record: StepRecord) -> None: ...

    def event(self, text: str, record: StepRecord | None) -> None: ...


class RolloutGuard:
    """`begin_tick(raw_obs)` when the strategy reads the robot, `decide(action)` when it sends; the
    returned action is what the robot executes (None: send nothing, as no safe hold exists yet)."""

    def __init__(self, monitor: SafetyMonitor, io: RobotIO, on_policy_reset: Callable[[], None] | None = None):
        self.monitor, self.io = monitor, io
        self.on_policy_reset = on_policy_reset
        monitor.on_policy_reset = self._reset_policy
        self._judge = ThreadPoolExecutor(1, thread_name_prefix="safety-rollout-judge")
        self._pending: Future | None = None
        self._ack = threading.Event()
        self.awaiting_ack = False
        self.listeners: list[GuardListener] = []
        self._ack_source = ""
        self.ticks = 0
        self.guard_s = 0.0  # wall time the guard added to the control thread, over all ticks
        self.outcomes: Counter[str] = Counter()  # per tick: its decision, or its fail-safe's kind

    # ---- per tick ---------------------------------------------------------------------------
    def begin_tick(self, raw_observation: dict) -> None:
        """Judges this tick's observation on the worker thread while the strategy computes its action."""
        start = time.perf_counter()
        if self._pending is not None:  # the last tick sent nothing (the robot kept its judged target)
            self._pending.result()
            self.monitor.decide(None)
        if self._ack.is_set():
            self._acknowledged()
        self._pending = self._judge.submit(self.monitor.observe, self.io.observation(raw_observation))
        self.guard_s += time.perf_counter() - start

    @property
    def has_tick(self) -> bool:
        return self._pending is not None

    def decide(self, action: dict) -> dict | None:
        """The action to execute for this tick's observation (never raises on a fault of the step)."""
        start = time.perf_counter()
        self._pending.result()
        self._pending = None
        policy_action = self.io.action_vector(action)
        try:
            decided = self.monitor.decide(policy_action)
        except NoSafeHoldError as error:  # nothing measured yet: no target holds the arm, so send nothing
            logger.warning("%s", error)
            self.guard_s += time.perf_counter() - start
            return None
        record = self.monitor.records[-1]
        self.ticks += 1
        self._notify(record)
        self.guard_s += time.perf_counter() - start
        return self.io.action_dict(decided)

    # ---- events and the operator -------------------------------------------------------------
    def summary(self) -> str:
        per_tick = self.guard_s / max(self.ticks, 1) * 1e3
        outcomes = ", ".join(f"{name} {count}" for name, count in self.outcomes.most_common())
        return f"{self.ticks} ticks ({outcomes}); the guard added {per_tick:.2f} ms per tick"

    def _notify(self, record: StepRecord) -> None:
        self.outcomes[record.fail_safe.name if record.fail_safe is not None else record.decision.name] += 1
        event = ""
        if record.stage == Stage.GIVE_UP and record.stage_started:
            self.awaiting_ack = record.awaiting_reset
            if self.awaiting_ack:
                event = "gave up: holding until an operator acknowledges"
        for listener in self.listeners:
            listener.step(record)
            if event:
                listener.event(event, record)

    def request_ack(self, source: str) -> None:
        """An operator's acknowledgement (a keystroke, a teleop takeover), from any thread; it takes
        effect on the next tick, and only while the guard holds after giving up."""
        if self.awaiting_ack:
            self._ack_source = source
            self._ack.set()

    def _acknowledged(self) -> None:
        self._ack.clear()
        source = self._ack_source
        self.awaiting_ack = False
        self.reset()
        for listener in self.listeners:
            listener.event(f"operator acknowledged ({source}): the layer is reset and the policy drives again", None)

    def _reset_policy(self) -> None:
        if self.on_policy_reset is not None:
            self.on_policy_reset()

    def reset(self) -> None:
        """A new episode, or the operator's acknowledgement: the monitor and the policy start over."""
        self._reset_policy()
        self.monitor.reset()

    def close(self) -> None:
        self._judge.shutdown(wait=True)
        self.monitor.detector_watchdog.close()
