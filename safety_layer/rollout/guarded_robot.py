"""GuardedRobot: LeRobot's thread-safe robot wrapper with the guard between the strategy and the robot.

Every rollout strategy reads observations and sends actions through `ctx.hardware.robot_wrapper`, so
putting the guard there keeps each strategy's own loop (recording, RTC, interpolation, teleop, reset
phases) as LeRobot wrote it (docs/decisions/0026-rollout-integration.md). The inference engine keeps
the plain wrapper it was built with: its background reads are not control ticks.
"""

from typing import Any

from lerobot.rollout.robot_wrapper import ThreadSafeRobot

from safety_layer.rollout.guard import RolloutGuard


class GuardedRobot(ThreadSafeRobot):
    def __init__(self, wrapper: ThreadSafeRobot, guard: RolloutGuard):
        super().__init__(wrapper.inner)
        self._lock = wrapper._lock  # one lock with the engine's wrapper: reads and writes stay serialised
        self.guard = guard

    def get_observation(self) -> dict[str, Any]:
        observation = super().get_observation()
        self.guard.begin_tick(observation)
        return observation

    def send_action(self, action: dict[str, Any]) -> Any:
        """Sends the guard's decision for the latest observation, never the strategy's action unjudged:
        a send without a fresh read (e.g. a return-to-home loop) reads the robot first."""
        if not self.guard.has_tick:
            self.guard.begin_tick(super().get_observation())
        decided = self.guard.decide(action)
        if decided is None:
            return {}
        return super().send_action(decided)
