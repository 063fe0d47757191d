"""A scripted expert with privileged state (bowl and apple poses): carry, hover, lower, release, lift.

Randomised per episode (speed, carry height, aim offset, action noise) so demonstrations are diverse,
and closed-loop on the true target position, so it follows a bowl that moves.
"""

from __future__ import annotations

import numpy as np

from lerobot_env_bowl import scene
from lerobot_env_bowl.constants import MAX_TRANSLATION_PER_STEP
from lerobot_env_bowl.env import BowlEnv


class ScriptedExpert:
    def __init__(self, env: BowlEnv, seed: int | None = None, noise: float = 1.0):
        self.env = env
        self.rng = np.random.default_rng(seed)
        self.noise = noise
        self.reset()

    def reset(self) -> None:
        rng, k = self.rng, self.noise
        self.speed = MAX_TRANSLATION_PER_STEP * rng.uniform(1.0 - 0.35 * k, 1.0)
        self.carry_height = scene.BOWL_HEIGHT + rng.uniform(0.10, 0.10 + 0.08 * k)
        self.release_height = scene.BOWL_HEIGHT + scene.APPLE_RADIUS + rng.uniform(0.015, 0.015 + 0.015 * k)
        self.aim_offset = rng.normal(0, 0.006 * k, size=2)
        self.action_noise = 0.0015 * k
        self.phase = "carry"
        self.release_steps = 0

    def act(self, observation: dict | None = None) -> np.ndarray:
        env = self.env
        grip = env.grip_pos
        target = env.target_bowl_pos
        if target[2] < scene.TABLE_TOP_Z - 0.1:  # the bowl was taken away: wait where we are
            return np.array([0, 0, 0, 0, 0, 0, float(self.phase in ("release", "retreat"))], dtype=np.float32)
        aim = target[:2] + self.aim_offset
        xy_err = aim - grip[:2]
        dist_xy = float(np.linalg.norm(xy_err))
        gripper = 0.0

        if self.phase == "carry":
            goal = np.array([*aim, max(self.carry_height, min(grip[2], self.carry_height + 0.12))])
            if dist_xy < 0.1:
                goal[2] = self.carry_height
            if dist_xy < 0.012 and abs(grip[2] - self.carry_height) < 0.03:
                self.phase = "lower"
        if self.phase == "lower":
            goal = np.array([*aim, self.release_height])
            if dist_xy > 0.03:  # the bowl moved away: go back up and follow it
                self.phase = "carry"
                goal = np.array([*aim, self.carry_height])
            elif grip[2] - self.release_height < 0.006:
                self.phase = "release"
        if self.phase == "release":
            goal, gripper = np.array([*grip[:2], self.release_height]), 1.0
            self.release_steps += 1
            if self.release_steps > 3:
                self.phase = "retreat"
        if self.phase == "retreat":
            goal, gripper = np.array([*grip[:2], self.carry_height + 0.05]), 1.0

        delta = goal - grip
        norm = np.linalg.norm(delta)
        if norm > self.speed:
            delta *= self.speed / norm
        delta += self.rng.normal(0, self.action_noise, size=3)
        state_rot = observation["agent_pos"][3:6] if observation is not None else np.zeros(3)
        drot = np.clip(-0.3 * np.asarray(state_rot, float) * np.array([1, 1, 0]), -0.15, 0.15)
        return np.array([*delta, *drot, gripper], dtype=np.float32)
