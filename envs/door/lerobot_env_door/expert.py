"""A scripted expert that grasps the handle where the perception estimate says it is (no privileged
state): hover above the estimate, descend onto the bar, close.

Randomised per episode (speed, hover height, aim, action noise) so demonstrations are diverse. It acts
on `observation["environment_state"]` and `observation["agent_pos"]` only, so it fails under anomalies
that corrupt the estimate exactly as a state policy would, and recovers when the estimate does.
"""

from __future__ import annotations

import numpy as np

from lerobot_env_door.constants import MAX_TRANSLATION_PER_STEP

CLOSE_STEPS = 3  # control steps with the gripper commanded closed before the grasp is judged


class ScriptedExpert:
    def __init__(self, seed: int | None = None, noise: float = 1.0):
        self.rng = np.random.default_rng(seed)
        self.noise = noise
        self.reset()

    def reset(self) -> None:
        rng, k = self.rng, self.noise
        self.speed = MAX_TRANSLATION_PER_STEP * rng.uniform(1.0 - 0.35 * k, 1.0)
        self.hover = rng.uniform(0.05, 0.05 + 0.04 * k)
        self.aim_offset = rng.normal(0, 0.002 * k, size=3)
        self.action_noise = 0.0015 * k
        self.phase = "hover"

    def act(self, observation: dict) -> np.ndarray:
        state = np.asarray(observation["agent_pos"], float)
        grip = state[:3]
        aim = np.asarray(observation["environment_state"], float) + self.aim_offset
        gripper = 1.0
        if self.phase == "hover":
            goal = aim + [0, 0, self.hover]
            if np.linalg.norm(goal - grip) < 0.01:
                self.phase = "descend"
        if self.phase == "descend":
            goal = aim
            if np.linalg.norm(aim[:2] - grip[:2]) > 0.03:  # the estimate moved: hover above it again
                self.phase, goal = "hover", aim + [0, 0, self.hover]
            elif np.linalg.norm(aim - grip) < 0.006:
                self.phase = "close"
        if self.phase == "close":
            goal, gripper = grip, 0.0
            if np.linalg.norm(aim - grip) > 0.02:  # the estimate moved (a fresh fix): go there instead
                self.phase, goal, gripper = "hover", aim + [0, 0, self.hover], 1.0
        delta = goal - grip
        norm = np.linalg.norm(delta)
        if norm > self.speed:
            delta *= self.speed / norm
        if self.phase != "close":
            delta = delta + self.rng.normal(0, self.action_noise, size=3)
        drot = np.clip(-0.3 * state[3:6], -0.15, 0.15)
        return np.array([*delta, *drot, gripper], dtype=np.float32)
