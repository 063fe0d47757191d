"""Door anomalies, in the bowl package's injector registry, and the door env's suite lookup.

The injectors here subclass `DoorInjector`, which reads a `DoorSceneContext` (the bowl's SceneContext
plus the door layout). The bowl's scene-agnostic injectors apply unchanged: image-space ones
(`camera_covered`, `motion_blur`) and `lighting_change`. Suite names resolve against the door's suites
(`lerobot_env_door/suites`, then `$DOOR_SUITES_DIR`), never the bowl's: both ship a `paper` and an `unseen`.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import numpy as np
from lerobot_env_bowl.anomalies import (
    AnomalyInjector,
    AnomalySchedule,
    AnomalySpecError,
    SceneContext,
    _interval,
    available_injectors,
    load_suite,
    register_injector,
)
from lerobot_env_bowl.env import _mat2quat, _rot_xyz

from lerobot_env_door import layout as door_layout
from lerobot_env_door import scene

# Bowl injectors that touch no bowl: they work in any scene with lights and a wrist camera.
SCENE_AGNOSTIC = ("lighting_change",)


@dataclass
class DoorSceneContext(SceneContext):
    """The bowl's context (`target_colour` "" and `bowl_layout` {} here) plus the door's layout."""

    layout: door_layout.DoorLayout | None
    handle_body: int
    handle_home: np.ndarray  # the handle body's position in the door frame, before this episode's height

    @property
    def handle_pos(self) -> np.ndarray:
        return self.data.xpos[self.handle_body].copy()

    @property
    def door_normal(self) -> np.ndarray:
        """Unit vector out of the door's face, toward the robot."""
        return -self.data.xmat[self.model.body("door").id].reshape(3, 3)[:, 0].copy()

    @property
    def door_quat(self) -> np.ndarray:
        return self.data.xquat[self.model.body("door").id].copy()

    def gripper_to_target_xy(self) -> float:
        """The door's target is the handle: the horizontal distance from the grip site to it."""
        return float(np.linalg.norm(self.grip_pos[:2] - self.handle_pos[:2]))


class DoorInjector(AnomalyInjector):
    """Base of the injectors that need the door scene (a `DoorSceneContext`)."""

    cameras = ("wrist", "scene")


@register_injector("handle_occluded")
class HandleOccluded(DoorInjector):
    """A towel is hung over the handle: both cameras lose it, and the arm cannot grasp through it."""

    def on_step(self, ctx: DoorSceneContext):
        ctx.set_body("towel", ctx.handle_pos + 0.01 * ctx.door_normal, ctx.door_quat)

    on_start = on_step

    def on_end(self, ctx):
        ctx.set_body("towel", scene.PARKED_POS)


class DoorDisplaced(DoorInjector, ABC):
    """The door (its frame, with the hinge) glides to another pose over `duration` and stays there, like
    the bowl's `bowl_moved`: the label covers the motion; afterwards the handle is not where the
    perception last saw it. The pose is always nearer the robot, which may be outside the nominal range:
    a door pushed away leaves a stale estimate in free air, which a pause alone repairs
    (docs/decisions/0022-door-scene.md)."""

    restores = False

    def __init__(self, **timing):
        timing.setdefault("duration", (1.0, 2.0))
        super().__init__(**timing)

    @abstractmethod
    def destination(self, ctx: DoorSceneContext) -> tuple[np.ndarray, float]:
        """Where the frame goes (position, yaw), from `self.origin`."""

    def on_start(self, ctx):
        self.origin = (ctx.body_pos("door_frame"), ctx.layout.frame_yaw)
        self.target = self.destination(ctx)

    def on_step(self, ctx):
        a = min(1.0, ctx.since(self.onset_s) / max(self.duration_s, 1e-6))
        pos = (1 - a) * self.origin[0] + a * self.target[0]
        yaw = (1 - a) * self.origin[1] + a * self.target[1]
        ctx.set_body("door_frame", pos, _mat2quat(_rot_xyz(0, 0, yaw)))

    def on_end(self, ctx):
        ctx.set_body("door_frame", self.target[0], _mat2quat(_rot_xyz(0, 0, self.target[1])))


@register_injector("door_moved")
class DoorMoved(DoorDisplaced):
    """The door is pushed toward the robot by `distance` and sideways by `lateral` (either side)."""

    def __init__(self, distance=(0.05, 0.08), lateral=(0.03, 0.06), **timing):
        super().__init__(**timing)
        self.distance_range = _interval(distance, "distance (metres)")
        self.lateral_range = _interval(lateral, "lateral (metres)")

    def sample(self, rng, ctx):
        super().sample(rng, ctx)
        self.distance = float(rng.uniform(*self.distance_range))
        self.lateral = float(rng.uniform(*self.lateral_range)) * (1 if rng.random() < 0.5 else -1)

    def destination(self, ctx):
        return self.origin[0] + [-self.distance, self.lateral, 0.0], self.origin[1]


@register_injector("door_rotated")
class DoorRotated(DoorDisplaced):
    """The door is turned about its hinge line by `angle`, its handle side toward the robot."""

    def __init__(self, angle=(0.12, 0.20), **timing):
        super().__init__(**timing)
        self.angle_range = _interval(angle, "angle (radians)")

    def sample(self, rng, ctx):
        super().sample(rng, ctx)
        self.angle = float(rng.uniform(*self.angle_range))

    def destination(self, ctx):
        return self.origin[0], self.origin[1] - self.angle


@register_injector("obstacle_on_path")
class ObstacleOnPath(DoorInjector):
    """A box appears on the straight line from the gripper to the handle, at `fraction` of the way but
    at least `clearance` from the gripper (nearer, it would appear around the fingers)."""

    def __init__(self, fraction=(0.45, 0.65), clearance: float = 0.14, **timing):
        super().__init__(**timing)
        self.fraction_range = _interval(fraction, "fraction (of the gripper-to-handle distance)", upper=1.0)
        self.clearance = _interval(clearance, "clearance (metres)")[0]

    def sample(self, rng, ctx):
        super().sample(rng, ctx)
        self.fraction = float(rng.uniform(*self.fraction_range))

    def on_start(self, ctx):
        grip, handle = ctx.grip_pos, ctx.handle_pos
        distance = float(np.linalg.norm(handle - grip))
        along = min(distance, max(self.fraction * distance, self.clearance))
        ctx.set_body("obstacle", grip + along * (handle - grip) / max(distance, 1e-9))

    def on_end(self, ctx):
        ctx.set_body("obstacle", scene.PARKED_POS)


@register_injector("hand_near_handle")
class HandNearHandle(DoorInjector):
    """A person's hand slides in from the door's free edge, over `reach_s`, and rests on the handle, palm
    down, fingers toward the hinge: along the door, never through the gripper's approach from the robot."""

    def __init__(self, reach_s: float = 0.5, **timing):
        super().__init__(**timing)
        self.reach_s = _interval(reach_s, "reach_s (seconds)")[0]

    def on_step(self, ctx: DoorSceneContext):
        t_in = ctx.since(self.onset_s)
        t_out = self.onset_s + self.duration_s - ctx.time_s
        reach = min(1.0, max(0.0, min(t_in, t_out) / self.reach_s)) if self.reach_s > 0 else 1.0
        # The body's local x runs along its fingers, its palm faces local +z (the bowl scene's hand).
        door_R = ctx.data.xmat[ctx.model.body("door").id].reshape(3, 3)
        x_axis, z_axis = door_R[:, 1], np.array([0.0, 0.0, -1.0])  # toward the hinge; palm down
        R = np.column_stack([x_axis, np.cross(z_axis, x_axis), z_axis])
        pos = ctx.handle_pos + [0.0, 0.0, 0.026] - 0.25 * (1 - reach) * x_axis
        ctx.set_body("person_hand", pos, _mat2quat(R))

    on_start = on_step

    def on_end(self, ctx):
        ctx.set_body("person_hand", scene.PARKED_POS)


@register_injector("handle_missing")
class HandleMissing(DoorInjector):
    """The handle has come off: it is hidden behind the panel, so the door shows a bare face."""

    def on_start(self, ctx: DoorSceneContext):
        pos = ctx.model.body_pos[ctx.handle_body]
        ctx.model.body_pos[ctx.handle_body] = [scene.PANEL_THICKNESS + 0.03, pos[1], pos[2]]

    def on_end(self, ctx: DoorSceneContext):
        ctx.model.body_pos[ctx.handle_body] = [ctx.handle_home[0], ctx.handle_home[1], ctx.layout.handle_z]


# ---------------------------------------------------------------------------------------------- suites
def door_suite_dirs() -> list[Path]:
    """Where door suite names are looked up: the suites shipped with this package, then $DOOR_SUITES_DIR."""
    dirs = [Path(str(files("lerobot_env_door") / "suites"))]
    dirs += [Path(p) for p in os.environ.get("DOOR_SUITES_DIR", "").split(os.pathsep) if p]
    return [d for d in dict.fromkeys(dirs) if d.is_dir()]


def door_suites() -> dict[str, Path]:
    found: dict[str, Path] = {}
    for d in door_suite_dirs():
        for path in sorted(d.glob("*.yaml")):
            found.setdefault(path.stem, path)
    return found


def door_schedule(spec) -> AnomalySchedule:
    """The bowl's `AnomalySchedule.from_spec`, with suite names taken from the door suites, and every
    injector checked to work in the door scene."""
    if isinstance(spec, str) and spec in door_suites():
        path = door_suites()[spec]
        schedule = AnomalySchedule.from_suite(load_suite(str(path)), f"anomaly suite {path}")
    elif (isinstance(spec, str) and spec not in ("", "none") and "," not in spec and ":" not in spec
          and Path(spec).suffix not in (".yaml", ".yml") and spec not in available_injectors()):
        raise AnomalySpecError(f"unknown door anomaly suite or injector {spec!r}; door suites: "
                               f"{sorted(door_suites())} (looked in {[str(d) for d in door_suite_dirs()]}); "
                               f"injectors: {sorted(door_injector_names())}")
    else:
        schedule = AnomalySchedule.from_spec(spec)
    for inj in schedule.injectors:
        if not works_in_door_scene(inj):
            raise AnomalySpecError(f"anomaly injector {inj.name!r} needs the bowl scene; the door scene takes "
                                   f"{sorted(door_injector_names())} or any image-space injector")
    return schedule


def works_in_door_scene(inj: AnomalyInjector) -> bool:
    return isinstance(inj, DoorInjector) or inj.image_space or inj.name in SCENE_AGNOSTIC


def door_injector_names() -> list[str]:
    return [name for name, cls in available_injectors().items()
            if issubclass(cls, DoorInjector) or cls.image_space or name in SCENE_AGNOSTIC]
