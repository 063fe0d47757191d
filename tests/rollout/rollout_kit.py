"""The simulated bowl robot behind the rollout guard, with faults to inject at the robot, the detector
and the strategy's action, and a scripted joint-space policy (docs/decisions/0026-rollout-integration.md)."""

import threading

import numpy as np
from lerobot.rollout.robot_wrapper import ThreadSafeRobot
from lerobot_robot_bowl_sim import MOTOR_KEYS, BowlSim, BowlSimConfig

from safety_layer.detector.debounce import NofMDebounce
from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.evaluation.preset import resolve_preset
from safety_layer.rollout.build import rollout_monitor
from safety_layer.rollout.guard import RobotIO, RolloutGuard
from safety_layer.rollout.guarded_robot import GuardedRobot

IMAGE_SIZE = 32
WRIST = "observation.images.wrist"


class RecordingSim(BowlSim):
    """The bowl robot that remembers what it was last sent and can corrupt its next observation."""

    def __init__(self, config: BowlSimConfig):
        super().__init__(config)
        self.sent: dict | None = None
        self.observation_fault = None  # raw observation -> corrupted one, for the next read only

    def get_observation(self) -> dict:
        observation = super().get_observation()
        fault, self.observation_fault = self.observation_fault, None
        return observation if fault is None else fault(observation)

    def send_action(self, action: dict) -> dict:
        self.sent = dict(action)
        return super().send_action(action)


class ScriptedScorer(AnomalyScorer):
    """Scores every wrist frame at `level` (the test sets it), or acts out an armed fault once."""

    threshold = 0.5
    start_threshold = None
    state_keys = ()

    def __init__(self):
        self.level, self.fault = 0.1, None
        self.gate = threading.Event()

    @property
    def camera_keys(self):
        return (WRIST,)

    @property
    def history_keys(self):
        return ()

    def score_views(self, views):
        fault, self.fault = self.fault, None
        if fault == "raise":
            raise RuntimeError("CUDA error: device-side assert")
        if fault == "hang":
            self.gate.wait(5.0)
        replies = {"none": None, "empty": {}, "nan": {WRIST: np.array([np.nan])}, "inf": {WRIST: np.array([np.inf])},
                   "text": {WRIST: "high"}, "two": {WRIST: np.ones(2)}, "list": [0.1]}
        if fault in replies:
            return replies[fault]
        return {WRIST: np.array([self.level], dtype=np.float32)}

    def make_debouncer(self):
        return NofMDebounce(2, 2)

    def reset(self):
        """No history."""

    def observe(self, views):
        """No history."""


def layer_config(*overrides: str):
    return resolve_preset("bowl_sim", overrides=[f"--frame_shape=[{IMAGE_SIZE},{IMAGE_SIZE},3]",
                                                 "--recovery.max_resets=0", "--release_pause_s=0", *overrides])


def guarded(robot: RecordingSim, scorer: AnomalyScorer, *overrides: str,
            on_policy_reset=None) -> GuardedRobot:
    io = RobotIO.from_features(robot.observation_features, robot.action_features)
    guard = RolloutGuard(rollout_monitor(layer_config(*overrides), scorer, None), io, on_policy_reset=on_policy_reset)
    return GuardedRobot(ThreadSafeRobot(robot), guard)


def joints_of(action: dict) -> np.ndarray:
    return np.array([action[k] for k in MOTOR_KEYS[:-1]])


def drift_policy(observation: dict, step: float = 0.02) -> dict:
    """A joint-space policy: every joint a little further than measured, the gripper kept closed (a joint
it cannot read it sends as 0.02: the guard must not pass that on)."""
    action = {k: float(observation.get(k, 0.0)) + step for k in MOTOR_KEYS[:-1]}
    action["gripper.pos"] = 0.0
    return action
