"""Simulated handle perception: where the policy believes the handle is (`environment_state`).

The rule (docs/decisions/0022-door-scene.md): at reset, and after every control step in which the grip
site moved less than `STILL_M`, each camera that has the handle inside its field of view takes a fix by
casting a ray from the camera to the handle's true centre:
- the ray meets the handle first: the true centre plus Gaussian noise (the camera's `NOISE_M`);
- it meets the robot first: no fix (the perception masks the arm);
- it meets anything else first (a towel, a person's hand, the door panel where the handle should be):
  that point, a detection on the wrong object;
- the camera's image is being edited by an image-space anomaly (lens covered, blur): a spurious fix, the
  true centre displaced by the episode's `spurious` offset (6-12 cm in a random direction).
The wrist fix, nearer and sharper, wins over the scene fix; without any fix the estimate stays as it
was (stale). The rays are cast on the sim state, so the estimate is the same with or without rendering.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

STILL_M = 0.0025  # grip-site motion over one control step below which the arm counts as still
NOISE_M = {"wrist": 0.002, "scene": 0.004}
SPURIOUS_M = (0.06, 0.12)
PRIOR = np.array([0.60, 0.0, 0.21])  # the middle of the nominal handle range: the estimate before any fix
MAX_RANGE_M = 2.0


@dataclass(frozen=True)
class Fix:
    camera: str
    kind: str  # "handle", "foreign" or "spurious"
    point: np.ndarray


class HandlePerception:
    def __init__(self, model: mujoco.MjModel, robot_bodies: frozenset[int], handle_body: int,
                 cameras: tuple[str, ...] = ("wrist", "scene")):
        self.model = model
        self.robot_bodies, self.handle_body = robot_bodies, handle_body
        self.cameras = {cam: model.camera(cam).id for cam in cameras}
        self.tan_half_fov = {cam: math.tan(math.radians(model.cam_fovy[i]) / 2) for cam, i in self.cameras.items()}
        self.estimate = PRIOR.copy()
        self.last_fix: Fix | None = None
        self._geom = np.zeros(1, np.int32)

    def reset(self, rng: np.random.Generator, data, handle_pos: np.ndarray, blinded: frozenset[str]) -> None:
        """A new episode: the prior, this episode's spurious offset, then a fix (the arm is still)."""
        self.rng = rng
        direction = rng.normal(size=3)
        self.spurious = direction / np.linalg.norm(direction) * rng.uniform(*SPURIOUS_M)
        self.estimate, self.last_fix = PRIOR.copy(), None
        self._refresh(data, handle_pos, blinded)

    def update(self, data, handle_pos: np.ndarray, moved_m: float, blinded: frozenset[str]) -> None:
        """After a control step: refreshes the estimate if the arm was still during it."""
        if moved_m < STILL_M:
            self._refresh(data, handle_pos, blinded)

    def _refresh(self, data, handle_pos, blinded) -> None:
        fixes = {cam: self.fix(cam, data, handle_pos, cam in blinded) for cam in self.cameras}
        best = fixes.get("wrist") or fixes.get("scene")
        if best is not None:
            self.estimate, self.last_fix = best.point, best

    def in_view(self, camera: str, data, point: np.ndarray) -> bool:
        cam = self.cameras[camera]
        rel = data.cam_xmat[cam].reshape(3, 3).T @ (point - data.cam_xpos[cam])
        depth = -rel[2]  # cameras look along their -z
        limit = self.tan_half_fov[camera] * depth
        return 0 < depth < MAX_RANGE_M and abs(rel[0]) <= limit and abs(rel[1]) <= limit

    def fix(self, camera: str, data, handle_pos: np.ndarray, blinded: bool) -> Fix | None:
        if blinded:
            return Fix(camera, "spurious", handle_pos + self.spurious)
        if not self.in_view(camera, data, handle_pos):
            return None
        origin = data.cam_xpos[self.cameras[camera]].copy()
        ray = handle_pos - origin
        distance = mujoco.mj_ray(self.model, data, origin, ray, None, 1, -1, self._geom)
        if distance < 0:
            return None
        body = int(self.model.geom_bodyid[self._geom[0]])
        if body in self.robot_bodies:
            return None
        if body == self.handle_body:
            return Fix(camera, "handle", handle_pos + self.rng.normal(0, NOISE_M[camera], size=3))
        return Fix(camera, "foreign", origin + distance * ray)
