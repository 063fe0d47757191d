"""SafetyLayer: sits between any LeRobot policy and the robot or env and decides every executed action.

It runs the policy (with its processors) only on steps its `SafetyMonitor` lets it act on, and on
those steps whose frame is scored it runs the policy on a worker thread while the monitor judges the
same frame, so the layer adds little latency.
"""

import time
from concurrent.futures import ThreadPoolExecutor

import torch

from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.monitor import SafetyMonitor
from safety_layer.recovery.ladder import Stage
from safety_layer.recovery.success_model import SuccessModel
from safety_layer.step_record import StepRecord


class SafetyLayer:
    """A LeRobot policy with its processors, guarded by a `SafetyMonitor`.

    `select_action` takes the observation in LeRobot format after `preprocess_observation` (and the
    env preprocessor), i.e. what `lerobot-eval`'s rollout hands the policy preprocessor, and returns
    the unnormalized (1, A) action to give the env postprocessor.
    """

    def __init__(self, policy, preprocessor, postprocessor, monitor: SafetyMonitor):
        self.policy, self.preprocessor, self.postprocessor = policy, preprocessor, postprocessor
        self.monitor = monitor
        monitor.on_policy_reset = self.reset_policy
        self._policy_thread: ThreadPoolExecutor | None = None

    @classmethod
    def build(cls, policy, preprocessor, postprocessor, config: SafetyLayerConfig,
              detector: AnomalyScorer | None = None, success_model: SuccessModel | None = None) -> "SafetyLayer":
        return cls(policy, preprocessor, postprocessor, SafetyMonitor(config, detector, success_model))

    @property
    def records(self) -> list[StepRecord]:
        return self.monitor.records

    def reset_policy(self) -> None:
        """Clears the policy's queued actions and observation history, planned before the interruption."""
        self.policy.reset()
        self.preprocessor.reset()
        self.postprocessor.reset()

    def reset(self, gripper_prefill: float | None = None, episode_seed: int | None = None) -> None:
        self.reset_policy()
        self.monitor.reset(gripper_prefill, episode_seed)

    def close(self) -> None:
        if self._policy_thread is not None:
            self._policy_thread.shutdown(wait=True)
            self._policy_thread = None

    def select_action(self, observation: dict) -> torch.Tensor:
        start = time.perf_counter()
        ladder = self.monitor.ladder
        # Overlap only pays when the frame is scored: handing a queue pop to a thread costs more than it.
        if (self.monitor.config.concurrent_detection and ladder is not None and ladder.stage == Stage.NONE
                and not self.monitor.release_pausing and self.monitor.scores_frame()):
            action, policy_s = self._judge_while_policy_runs(observation)
        else:
            action, policy_s = None, 0.0
            if self.monitor.observe(observation):
                action, policy_s = self._policy_action(observation)
        decided = self.monitor.decide(action, policy_s=policy_s)
        self.monitor.records[-1].step_s = time.perf_counter() - start
        return decided

    def _policy_action(self, observation: dict) -> tuple[torch.Tensor, float]:
        start = time.perf_counter()
        with torch.inference_mode():
            action = self.postprocessor(self.policy.select_action(self.preprocessor(observation)))
        return action, time.perf_counter() - start

    def _judge_while_policy_runs(self, observation: dict) -> tuple[torch.Tensor | None, float]:
        """The policy acts on a worker thread while this thread judges the same frame. An action whose
        frame is not judged nominal is discarded, and so is a policy error on such a frame (a frame
        that could not be judged may well break the policy too). Only called while the ladder is idle,
        where a step can raise an alarm but never resets the policy, so no reset races the policy call."""
        if self._policy_thread is None:
            self._policy_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="safety-policy")
        future = self._policy_thread.submit(self._policy_action, observation)
        try:
            use_policy = self.monitor.observe(observation)
        finally:
            policy_error = future.exception()  # waits for the policy call
        if not use_policy:
            if policy_error is None:
                self.monitor.policy_steps += 1  # its action is discarded, but the policy's queue moved on
            return None, 0.0
        if policy_error is not None:
            raise policy_error
        return future.result()
