"""SafetyLayer: sits between any LeRobot policy and the robot or env and decides every executed action.

It runs the policy (with its processors) only on steps its `SafetyMonitor` lets it act on, and on
those steps whose frame is scored it runs the policy on a worker thread while the monitor judges the
same frame, so the layer adds little latency.
"""

import time

import torch

from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.monitor import NoSafeHoldError, SafetyMonitor
from safety_layer.recovery.ladder import Stage
from safety_layer.recovery.success_model import SuccessModel
from safety_layer.step_record import FailSafe, StepRecord
from safety_layer.watchdog import Outcome, Watchdog


class SafetyLayer:
    """A LeRobot policy with its processors, guarded by a `SafetyMonitor`.

    `select_action` takes the observation in LeRobot format after `preprocess_observation` (and the
    env preprocessor), i.e. what `lerobot-eval`'s rollout hands the policy preprocessor, and returns
    the unnormalized (1, A) action to give the env postprocessor. It never raises on a fault of the
    step (`NoSafeHoldError` aside: an absolute action space before any state was measured).
    """

    def __init__(self, policy, preprocessor, postprocessor, monitor: SafetyMonitor):
        self.policy, self.preprocessor, self.postprocessor = policy, preprocessor, postprocessor
        self.monitor = monitor
        monitor.on_policy_reset = self.reset_policy
        periods = monitor.config.policy_budget_periods
        self.policy_budget_s = None if periods is None else periods / monitor.layout.fps
        self._policy_worker = Watchdog("safety-policy")
        self._warm = False  # the policy's first call waits without a bound (lazy loading)

    @classmethod
    def build(cls, policy, preprocessor, postprocessor, config: SafetyLayerConfig,
              detector: AnomalyScorer | None = None, success_model: SuccessModel | None = None) -> "SafetyLayer":
        """Validates the config, the detector's presence and the success model against the layout (the
        monitor's constructor raises, naming the field or file and the fix) before any step runs."""
        return cls(policy, preprocessor, postprocessor, SafetyMonitor(config, detector, success_model))

    @property
    def records(self) -> list[StepRecord]:
        return self.monitor.records

    def reset_policy(self) -> None:
        """Clears the policy's queued actions and observation history, planned before the interruption.
        While a late policy call still runs, the reset is queued behind it on the policy's worker."""
        if self._policy_worker.busy:
            self._policy_worker.submit(self._reset_policy_now)
        else:
            self._reset_policy_now()

    def _reset_policy_now(self) -> None:
        self.policy.reset()
        self.preprocessor.reset()
        self.postprocessor.reset()

    def reset(self, gripper_prefill: float | None = None, episode_seed: int | None = None) -> None:
        """A new episode, or the operator's acknowledgement after the layer gave up."""
        self.reset_policy()
        self.monitor.reset(gripper_prefill, episode_seed)

    def close(self) -> None:
        self._policy_worker.close()
        self.monitor.detector_watchdog.close()

    def select_action(self, observation: dict) -> torch.Tensor:
        start = time.perf_counter()
        try:
            decided = self._select_action(observation)
        except NoSafeHoldError:
            raise
        except Exception as error:  # nothing escapes the control loop
            decided = self.monitor.hold_instead(FailSafe.LAYER_ERROR,
                                                f"the layer raised {type(error).__name__}: {error}")
        self.monitor.records[-1].step_s = time.perf_counter() - start
        return decided

    def _select_action(self, observation: dict) -> torch.Tensor:
        monitor, ladder = self.monitor, self.monitor.ladder
        # Overlap only pays when the frame is scored: handing a queue pop to a thread costs more than it.
        if (monitor.config.concurrent_detection and ladder is not None and ladder.stage == Stage.NONE
                and not monitor.release_pausing and not self._policy_worker.busy and monitor.scores_frame()):
            return self._judge_while_policy_runs(observation)
        if not monitor.observe(observation):
            return monitor.decide(None)
        return self._decide(self._run_policy(observation))

    def _policy_action(self, observation: dict) -> tuple[torch.Tensor, float]:
        """(the policy's action, the seconds it took)."""
        start = time.perf_counter()
        with torch.inference_mode():
            action = self.postprocessor(self.policy.select_action(self.preprocessor(observation)))
        return action, time.perf_counter() - start

    def _budget(self) -> float | None:
        return self.policy_budget_s if self._warm else None

    def _run_policy(self, observation: dict) -> Outcome:
        """The policy's action for `observation`: inline without a budget, else on its watchdog."""
        if self.policy_budget_s is None:
            try:
                return Outcome(value=self._policy_action(observation))
            except Exception as error:
                return Outcome(error=error)
        return self._policy_worker.call(self._budget(), self._policy_action, observation)

    def _decide(self, outcome: Outcome) -> torch.Tensor:
        """The monitor's decision on the policy call's outcome."""
        self._warm = self._warm or not outcome.late
        if outcome.late:
            # Its action, when it comes, is for a frame long gone, and its queue moved on: reset it after.
            self._policy_worker.submit(self._reset_policy_now)
            self.monitor.policy_steps = 0
            budget = self.monitor.config.policy_budget_periods
            behind = "; an earlier call is still running" if outcome.queued_behind else ""
            return self.monitor.decide(None, 0.0, (
                FailSafe.POLICY_TOO_SLOW, f"policy gave no action within {outcome.seconds * 1e3:.0f} ms: over "
                f"the {self.policy_budget_s * 1e3:.0f} ms budget ({budget:g} control periods){behind}"))
        if outcome.error is not None:
            error = outcome.error
            return self.monitor.decide(None, 0.0, (
                FailSafe.POLICY_ERROR, f"the policy or its processors raised {type(error).__name__}: {error}"))
        return self.monitor.decide(*outcome.value)

    def _judge_while_policy_runs(self, observation: dict) -> torch.Tensor:
        """The policy acts on its worker thread while this thread judges the same frame. An action whose
        frame is not judged nominal is discarded, and so is a policy error on such a frame (a frame
        that could not be judged may well break the policy too). Only called while the ladder is idle,
        where a step can raise an alarm but never resets the policy, so no reset races the policy call."""
        start = time.perf_counter()
        future = self._policy_worker.submit(self._policy_action, observation)
        use_policy = self.monitor.observe(observation)
        budget = self._budget()
        left = None if budget is None else max(0.0, budget - (time.perf_counter() - start))
        outcome = self._policy_worker.wait(future, left)
        outcome.seconds = time.perf_counter() - start
        if not use_policy:
            if outcome.late:
                self._policy_worker.submit(self._reset_policy_now)
                self.monitor.policy_steps = 0
            elif outcome.error is None:
                self.monitor.policy_steps += 1  # its action is discarded, but the policy's queue moved on
            return self.monitor.decide(None)
        return self._decide(outcome)
