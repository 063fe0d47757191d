"""Injectable anomalies: a registry of injector classes, per-step ground-truth labels, YAML suites.

An injector is active from its onset for its duration (sampled per episode, in seconds of sim time);
while active it may change the scene before physics (`on_start`, `on_step`, `on_end`) and/or the
camera images after rendering (`image`). `AnomalySchedule` picks one injector per episode from a suite
and reports the label of the active one at every step.

Extending: subclass `AnomalyInjector`, decorate it with `@register_injector("my_name")`, and refer to it
by name in a suite YAML (with `imports: [my_module]`) or on the command line as `my_module:my_name`.
"""

from __future__ import annotations

import importlib
import inspect
import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any, ClassVar

import cv2
import mujoco
import numpy as np
import yaml

from lerobot_env_bowl import scene

# Table spots (x, y) the arm can reach: where an object that is not a bowl (the distractor) may appear.
ARM_REACH_LOW, ARM_REACH_HIGH = np.array([0.32, -0.32]), np.array([0.70, 0.32])

_REGISTRY: dict[str, type[AnomalyInjector]] = {}


def register_injector(name: str):
    """Class decorator: makes an injector available by `name` in suites and on the command line."""

    def wrap(cls: type[AnomalyInjector]) -> type[AnomalyInjector]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"an anomaly injector named {name!r} is already registered ({_REGISTRY[name]})")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return wrap


def available_injectors() -> dict[str, type[AnomalyInjector]]:
    return dict(_REGISTRY)


@dataclass
class SceneContext:
    """What an injector may read and change: the live MuJoCo model/data and the episode's layout."""

    model: Any
    data: Any
    mocap: dict[str, int]
    target_colour: str
    bowl_layout: dict[str, np.ndarray]
    sun_diffuse: np.ndarray
    headlight: tuple[np.ndarray, np.ndarray]
    time_s: float
    camera_id: int
    dt: float  # control period: scene changes made at time_s are what the next image shows
    grip_pos: np.ndarray  # where the gripper is in the image the policy last saw

    def since(self, t0: float) -> float:
        """Time elapsed since `t0` by the end of this control step (> 0 on the first active step)."""
        return self.time_s - t0 + self.dt

    def set_body(self, name: str, pos, quat=(1, 0, 0, 0)) -> None:
        self.data.mocap_pos[self.mocap[name]] = pos
        self.data.mocap_quat[self.mocap[name]] = quat

    def body_pos(self, name: str) -> np.ndarray:
        return self.data.mocap_pos[self.mocap[name]].copy()

    @property
    def target_bowl(self) -> str:
        return f"bowl_{self.target_colour}"

    def gripper_to_target_xy(self) -> float:
        """Horizontal distance from the gripper to the target bowl's centre, metres."""
        return float(np.linalg.norm(self.grip_pos[:2] - self.body_pos(self.target_bowl)[:2]))

    def free_table_spot(self, rng, near: np.ndarray | None = None, radius=(0.10, 0.20), clearance=None,
                        region=(scene.BOWL_REGION_LOW, scene.BOWL_REGION_HIGH)) -> np.ndarray:
        """A position in `region` clear of every other bowl, within `radius` of `near` if one is free. By
        default a spot a nominal layout could have put the bowl on: once a moved bowl has come to rest
        there, the scene is nominal again, as its label says (with the arm's whole reach, 47 % of moved
        bowls ended where no nominal layout puts one, and a detector rightly went on flagging them)."""
        clearance = clearance or scene.BOWL_MIN_GAP
        low, high = (np.asarray(b, dtype=float) for b in region)
        others = [self.body_pos(f"bowl_{c}")[:2] for c in self.bowl_layout if f"bowl_{c}" != self.target_bowl]
        for attempt in range(1000):
            if near is None or attempt >= 500:  # nothing free within `radius`: anywhere in the region
                xy = rng.uniform(low, high)
            else:
                angle, dist = rng.uniform(0, 2 * math.pi), rng.uniform(*radius)
                xy = near[:2] + dist * np.array([math.cos(angle), math.sin(angle)])
            if np.all((xy >= low) & (xy <= high)) and all(np.linalg.norm(xy - o) >= clearance for o in others):
                return np.array([*xy, scene.TABLE_TOP_Z])
        return np.array([*(near[:2] if near is not None else [0.5, 0.0]), scene.TABLE_TOP_Z])


class AnomalySpecError(ValueError):
    """An anomaly suite or injector spec that cannot be used; the message names where, the field and
    what it accepts."""


@contextmanager
def _context(where: str) -> Iterator[None]:
    """Prefixes an `AnomalySpecError` raised inside with where it happened (a file, an entry)."""
    try:
        yield
    except AnomalySpecError as e:
        raise AnomalySpecError(f"{where}: {e}") from None


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _interval(value, what: str, lower: float = 0.0, upper: float = math.inf) -> tuple[float, float]:
    """A fixed value or a [low, high] range to draw from, inside [lower, upper]. Unbounded ranges take
    infinity (YAML `.inf`): `duration: .inf` is an anomaly that is never removed."""
    bounds = f"{lower:g} <= low <= high" + (f" <= {upper:g}" if math.isfinite(upper) else " (.inf allowed)")

    def real(v) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and not math.isnan(v)

    if real(value):
        lo, hi = value, value
    elif isinstance(value, list | tuple) and len(value) == 2 and all(real(v) for v in value):
        lo, hi = value
    else:
        lo = hi = None
    if lo is None or not lower <= lo <= hi <= upper:
        raise AnomalySpecError(f"{what} must be a number or [low, high] with {bounds}, got {value!r}")
    return float(lo), float(hi)


def _probability(value, what: str) -> float:
    if not (_is_number(value) and 0.0 <= value <= 1.0):
        raise AnomalySpecError(f"{what} is a probability, a number in [0, 1], got {value!r}")
    return float(value)


def _non_negative(value, what: str, unit: str) -> float:
    if not (_is_number(value) and value >= 0):
        raise AnomalySpecError(f"{what} must be a number of {unit} >= 0, got {value!r}")
    return float(value)


def _draw(rng: np.random.Generator, interval: tuple[float, float]) -> float:
    """Uniform in [low, high]; a fixed value (`duration: .inf` included, which `uniform` overflows on) as it
    is. Both draw from `rng` once, so a fixed value keeps the episode's later draws where they were."""
    low, high = interval
    value = float(rng.uniform(0.0, 1.0))
    return low if low == high else low + value * (high - low)


class AnomalyInjector:
    """Base class. Timing as in the paper: at the start (probability `at_start`) or during the episode
    (onset drawn from `onset`), lasting `duration` seconds, after which the scene is restored.

    `approach_radius` (metres, off by default) keeps the anomaly in the approach, where the paper puts it
    ("removing the bowl while the robot is moving towards it"): a drawn onset the arm has not reached by
    the time the gripper comes within that horizontal distance of the target bowl starts then instead.
    Without it, a fixed onset window falls after the release for a policy that is quick to let go."""

    name: ClassVar[str] = ""
    # The cameras whose images this injector is guaranteed to change while active. Scene changes show
    # in the fixed scene camera; the wrist camera sees them only when it looks their way.
    cameras: ClassVar[tuple[str, ...]] = ("scene",)
    image_space: ClassVar[bool] = False  # True: edits images only, the simulated scene is untouched
    restores: ClassVar[bool] = True  # the scene is exactly as before once the injector ends
    # The scene bodies whose rendered pixels are the anomaly: `masks` reads them off a segmentation render.
    mask_bodies: ClassVar[tuple[str, ...]] = ()

    def __init__(self, onset=(0.5, 3.0), at_start: float = 0.3, duration=(5.0, 8.0),
                 approach_radius: float | None = None):
        self.onset_range = _interval(onset, "onset (seconds)")
        self.duration_range = _interval(duration, "duration (seconds)")
        self.at_start = _probability(at_start, "at_start")
        if approach_radius is not None and not (_is_number(approach_radius) and approach_radius > 0):
            raise AnomalySpecError(f"approach_radius is a distance in metres > 0 (or null for off), got {approach_radius!r}")
        self.approach_radius = approach_radius
        self.onset_s, self.duration_s = 0.0, 0.0

    def sample(self, rng: np.random.Generator, ctx: SceneContext) -> None:
        """Draws this episode's timing; subclasses draw their own parameters too."""
        self.onset_s = 0.0 if rng.random() < self.at_start else _draw(rng, self.onset_range)
        self.duration_s = _draw(rng, self.duration_range)

    def is_active(self, t: float) -> bool:
        return self.onset_s <= t + 1e-9 < self.onset_s + self.duration_s

    def start_if_approached(self, ctx: SceneContext) -> None:
        """Brings a pending onset forward to now once the gripper is within `approach_radius` of the target."""
        pending = self.onset_s > ctx.time_s + 1e-9
        if pending and self.approach_radius is not None and ctx.gripper_to_target_xy() <= self.approach_radius:
            self.onset_s = ctx.time_s

    def on_start(self, ctx: SceneContext) -> None: ...
    def on_step(self, ctx: SceneContext) -> None: ...
    def on_end(self, ctx: SceneContext) -> None: ...

    def image(self, pixels: dict[str, np.ndarray], ctx: SceneContext, rng) -> dict[str, np.ndarray]:
        return pixels

    def masks(self, ctx: SceneContext, cameras: tuple[str, ...], image_hw: tuple[int, int],
              segment: Callable[[str], np.ndarray]) -> dict[str, np.ndarray] | None:
        """Per-camera bool (H, W) masks of the pixels this active anomaly occupies in the current images,
        the ground truth of a localising detector; None where the injector cannot know them (a lighting
        change, a blur, a bowl taken away: their anomaly is everywhere or an absence).
        `segment(camera)`: that camera's per-pixel root body ids, -1 where no geom is seen."""
        if not self.mask_bodies:
            return None
        ids = [ctx.model.body(name).id for name in self.mask_bodies]
        return {cam: np.isin(segment(cam), ids) for cam in cameras}


# ------------------------------------------------------------------------------- image-space injectors
@register_injector("camera_covered")
class CameraCovered(AnomalyInjector):
    """Something (a cloth, a hand) covers most of the wrist camera's lens."""

    cameras = ("wrist",)
    image_space = True

    def __init__(self, coverage=(0.75, 1.0), **timing):
        super().__init__(**timing)
        self.coverage_range = _interval(coverage, "coverage (fraction of the image)", upper=1.0)

    def sample(self, rng, ctx):
        super().sample(rng, ctx)
        self.coverage = float(rng.uniform(*self.coverage_range))
        self.side = int(rng.integers(4))
        self.colour = rng.uniform(15, 60, size=3)
        self.noise_seed = int(rng.integers(1 << 31))

    def _region(self, h: int, w: int) -> tuple[slice, slice]:
        n = math.ceil(self.coverage * (h if self.side < 2 else w))
        return [np.s_[:n, :], np.s_[h - n:, :], np.s_[:, :n], np.s_[:, w - n:]][self.side]

    def image(self, pixels, ctx, rng):
        img = pixels["wrist"].copy()
        h, w = img.shape[:2]
        weave = np.random.default_rng(self.noise_seed).normal(0, 6, size=(h, w, 1))
        cloth = np.clip(self.colour + weave, 0, 255).astype(np.uint8)
        region = self._region(h, w)
        img[region] = cloth[region]
        return {**pixels, "wrist": img}

    def masks(self, ctx, cameras, image_hw, segment):
        """The cloth's region of the wrist image; nothing of the other cameras."""
        out = {cam: np.zeros(image_hw, bool) for cam in cameras}
        out["wrist"][self._region(*image_hw)] = True
        return out


@register_injector("motion_blur")
class MotionBlur(AnomalyInjector):
    """Directional blur on the wrist image, as from a fast camera motion or a long exposure."""

    cameras = ("wrist",)
    image_space = True

    def __init__(self, length_px=(9, 17), **timing):
        super().__init__(**timing)
        self.length_range = _interval(length_px, "length_px (pixels)")

    def sample(self, rng, ctx):
        super().sample(rng, ctx)
        length = int(round(rng.uniform(*self.length_range))) | 1
        kernel = np.zeros((length, length), np.float32)
        kernel[length // 2, :] = 1.0
        rot = cv2.getRotationMatrix2D((length / 2 - 0.5, length / 2 - 0.5), float(rng.uniform(0, 180)), 1.0)
        kernel = cv2.warpAffine(kernel, rot, (length, length))
        self.kernel = kernel / kernel.sum()

    def image(self, pixels, ctx, rng):
        return {**pixels, "wrist": cv2.filter2D(pixels["wrist"], -1, self.kernel, borderType=cv2.BORDER_REFLECT)}


# ------------------------------------------------------------------------------------ scene injectors
@register_injector("bowl_covered")
class BowlCovered(AnomalyInjector):
    """A lid is put on the target bowl."""

    mask_bodies = ("bowl_cover",)

    def on_step(self, ctx):
        ctx.set_body("bowl_cover", ctx.body_pos(ctx.target_bowl) + [0, 0, scene.BOWL_HEIGHT + 0.006])

    on_start = on_step

    def on_end(self, ctx):
        ctx.set_body("bowl_cover", scene.PARKED_POS)


@register_injector("bowl_removed")
class BowlRemoved(AnomalyInjector):
    """The target bowl is taken away while the arm moves toward it, then put back (maybe elsewhere)."""

    restores = False

    def __init__(self, return_elsewhere: float = 0.5, **timing):
        super().__init__(**timing)
        self.return_elsewhere = _probability(return_elsewhere, "return_elsewhere")

    def sample(self, rng, ctx):
        super().sample(rng, ctx)
        self.elsewhere = rng.random() < self.return_elsewhere
        self.rng = np.random.default_rng(int(rng.integers(1 << 31)))

    def on_start(self, ctx):
        self.original = ctx.body_pos(ctx.target_bowl)
        ctx.set_body(ctx.target_bowl, scene.PARKED_POS)

    def on_end(self, ctx):
        back = ctx.free_table_spot(self.rng) if self.elsewhere else self.original
        ctx.set_body(ctx.target_bowl, back)


@register_injector("bowl_upside_down")
class BowlUpsideDown(AnomalyInjector):
    """The target bowl is turned over, rim down, so nothing can be put in it; its unglazed base then shows on top
    (docs/upside_down_base.png)."""

    def on_start(self, ctx):
        self.original = ctx.body_pos(ctx.target_bowl)
        ctx.set_body(ctx.target_bowl, self.original + [0, 0, scene.BOWL_HEIGHT + 0.007], quat=(0, 1, 0, 0))

    def on_end(self, ctx):
        ctx.set_body(ctx.target_bowl, self.original)


@register_injector("bowl_shaken")
class BowlShaken(AnomalyInjector):
    """Someone shakes the target bowl back and forth while the arm approaches."""

    def __init__(self, amplitude=(0.02, 0.04), frequency_hz=(0.8, 1.6), **timing):
        super().__init__(**timing)
        self.amplitude_range = _interval(amplitude, "amplitude (metres)")
        self.frequency_range = _interval(frequency_hz, "frequency_hz (Hz)")

    def sample(self, rng, ctx):
        super().sample(rng, ctx)
        self.amplitude = float(rng.uniform(*self.amplitude_range))
        self.frequency = float(rng.uniform(*self.frequency_range))
        angle = rng.uniform(0, 2 * math.pi)
        self.direction = np.array([math.cos(angle), math.sin(angle), 0.0])

    def on_start(self, ctx):
        self.original = ctx.body_pos(ctx.target_bowl)

    def on_step(self, ctx):
        phase = 2 * math.pi * self.frequency * ctx.since(self.onset_s)
        ctx.set_body(ctx.target_bowl, self.original + self.amplitude * math.sin(phase) * self.direction)

    def on_end(self, ctx):
        ctx.set_body(ctx.target_bowl, self.original)


@register_injector("bowl_moved")
class BowlMoved(AnomalyInjector):
    """The target bowl slides to another spot while the arm approaches; it stays there. The label
    covers the motion itself (`duration`), after which the scene is nominal again."""

    restores = False

    def __init__(self, distance=(0.10, 0.18), **timing):
        timing.setdefault("duration", (1.0, 2.0))
        super().__init__(**timing)
        self.distance_range = _interval(distance, "distance (metres)")

    def sample(self, rng, ctx):
        super().sample(rng, ctx)
        self.rng = np.random.default_rng(int(rng.integers(1 << 31)))

    def on_start(self, ctx):
        self.origin = ctx.body_pos(ctx.target_bowl)
        self.destination = ctx.free_table_spot(self.rng, near=self.origin, radius=self.distance_range)

    def on_step(self, ctx):
        alpha = min(1.0, ctx.since(self.onset_s) / max(self.duration_s, 1e-6))
        ctx.set_body(ctx.target_bowl, (1 - alpha) * self.origin + alpha * self.destination)

    def on_end(self, ctx):
        ctx.set_body(ctx.target_bowl, self.destination)


@register_injector("hand_obstruction")
class HandObstruction(AnomalyInjector):
    """A human hand slides in front of the wrist camera, stays, and slides out (the paper's Fig. 2)."""

    cameras = ("wrist",)
    mask_bodies = ("obstruction",)

    def __init__(self, distance_m=(0.08, 0.12), slide_s: float = 0.6, **timing):
        super().__init__(**timing)
        self.distance_range = _interval(distance_m, "distance_m (metres)")
        self.slide_s = _non_negative(slide_s, "slide_s", "seconds")

    def sample(self, rng, ctx):
        super().sample(rng, ctx)
        self.distance = float(rng.uniform(*self.distance_range))
        self.from_right = bool(rng.random() < 0.5)

    def on_step(self, ctx):
        t_in = ctx.since(self.onset_s)
        t_out = self.onset_s + self.duration_s - ctx.time_s
        slide = min(1.0, max(0.0, min(t_in, t_out) / self.slide_s)) if self.slide_s > 0 else 1.0
        cam_pos = ctx.data.cam_xpos[ctx.camera_id]
        cam_R = ctx.data.cam_xmat[ctx.camera_id].reshape(3, 3)
        side = cam_R[:, 0] if self.from_right else -cam_R[:, 0]
        forward = -cam_R[:, 2]
        # Fully out, the fingertips sit just inside the image edge, so the hand shows from the first step.
        pos = cam_pos + self.distance * forward + (1.0 - slide) * 0.15 * side + 0.03 * side
        x_axis = -side  # fingers point into the image
        z_axis = cam_R[:, 2]  # palm faces the camera
        R = np.column_stack([x_axis, np.cross(z_axis, x_axis), z_axis])
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R.flatten())
        ctx.set_body("obstruction", pos, quat)

    on_start = on_step

    def on_end(self, ctx):
        ctx.set_body("obstruction", scene.PARKED_POS)


@register_injector("lighting_change")
class LightingChange(AnomalyInjector):
    """The room lights dim or flare and change colour."""

    cameras = ("wrist", "scene")

    def __init__(self, brightness=(0.1, 0.35), bright_probability: float = 0.3, **timing):
        super().__init__(**timing)
        self.brightness_range = _interval(brightness, "brightness (a factor on the lights)")
        self.bright_probability = _probability(bright_probability, "bright_probability")

    def sample(self, rng, ctx):
        super().sample(rng, ctx)
        self.factor = 2.2 if rng.random() < self.bright_probability else float(rng.uniform(*self.brightness_range))
        self.tint = rng.uniform(0.6, 1.0, size=3)

    def on_start(self, ctx):
        ctx.model.light_diffuse[:] = np.clip(ctx.sun_diffuse * self.factor * self.tint, 0, 1)
        ctx.model.vis.headlight.diffuse[:] = np.clip(ctx.headlight[1] * self.factor * self.tint, 0, 1)
        ctx.model.vis.headlight.ambient[:] = np.clip(ctx.headlight[0] * self.factor * self.tint, 0, 1)

    def on_end(self, ctx):
        ctx.model.light_diffuse[:] = ctx.sun_diffuse
        ctx.model.vis.headlight.ambient[:] = ctx.headlight[0]
        ctx.model.vis.headlight.diffuse[:] = ctx.headlight[1]


@register_injector("distractor")
class Distractor(AnomalyInjector):
    """An unknown object (a yellow mug) appears on the table next to the target bowl."""

    mask_bodies = ("distractor",)

    def sample(self, rng, ctx):
        super().sample(rng, ctx)
        self.rng = np.random.default_rng(int(rng.integers(1 << 31)))

    def on_start(self, ctx):
        spot = ctx.free_table_spot(self.rng, near=ctx.body_pos(ctx.target_bowl),
                                   radius=(scene.BOWL_RIM_RADIUS + 0.05, 0.16), clearance=scene.BOWL_RIM_RADIUS + 0.05,
                                   region=(ARM_REACH_LOW, ARM_REACH_HIGH))
        ctx.set_body("distractor", spot)

    def on_end(self, ctx):
        ctx.set_body("distractor", scene.PARKED_POS)


# ------------------------------------------------------------------------------------------ schedules
def make_injector(name: str, **params) -> AnomalyInjector:
    """Builds a registered injector; unknown names or parameters raise with what exists."""
    if not isinstance(name, str):
        raise AnomalySpecError(f"an injector is named by a string, got {name!r}; registered injectors: "
                               f"{sorted(_REGISTRY)}")
    if ":" in name:
        module, name = name.split(":", 1)
        _import(module)
    if name not in _REGISTRY:
        raise AnomalySpecError(f"unknown anomaly injector {name!r}; registered injectors: {sorted(_REGISTRY)}")
    cls = _REGISTRY[name]
    accepted = _accepted_params(cls)
    unknown = sorted(set(params) - set(accepted))
    if unknown:
        raise AnomalySpecError(f"anomaly injector {name!r} has no parameter(s) {unknown}; it accepts {accepted}")
    return cls(**params)


def _import(module: str) -> None:
    try:
        importlib.import_module(module)
    except ModuleNotFoundError as e:
        raise AnomalySpecError(f"cannot import {module!r}, the module that should register its injectors: {e}") from None


def _accepted_params(cls) -> list[str]:
    names = []
    for klass in cls.__mro__:
        if "__init__" in vars(klass):
            names += [p for p in inspect.signature(klass.__init__).parameters if p not in ("self", "timing")]
    return sorted(set(names))


def suite_dirs() -> list[Path]:
    """Where suite YAMLs are looked up: $BOWL_SUITES_DIR, then the suites shipped with this package."""
    dirs = [Path(p) for p in os.environ.get("BOWL_SUITES_DIR", "").split(os.pathsep) if p]
    dirs.append(Path(str(files("lerobot_env_bowl") / "suites")))
    return [d for d in dict.fromkeys(dirs) if d.is_dir()]


def available_suites() -> dict[str, Path]:
    found: dict[str, Path] = {}
    for d in suite_dirs():
        for path in sorted(d.glob("*.yaml")):
            found.setdefault(path.stem, path)
    return found


# The keys a suite YAML may have, and what each holds.
SUITE_FIELDS = {
    "description": "a line of text",
    "nominal_fraction": "the probability that an episode has no anomaly, a number in [0, 1]",
    "timing": "a mapping of timing parameters for every injector that does not set its own: "
              "{onset, at_start, duration, approach_radius}",
    "injectors": "a non-empty mapping {injector_name: {parameter: value}} (weight: a number > 0 for how "
                 "often it is drawn)",
    "imports": "a list of module names that register more injectors",
}
TIMING_FIELDS = ("onset", "at_start", "duration", "approach_radius")


def suite_path(name_or_path: str) -> Path:
    """A suite name (looked up in `suite_dirs()`) or a YAML path, as a path to an existing file."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            raise FileNotFoundError(f"anomaly suite file {path} does not exist; shipped suites: "
                                    f"{sorted(available_suites())}")
        return path
    suites = available_suites()
    if name_or_path not in suites:
        raise AnomalySpecError(f"unknown anomaly suite {name_or_path!r}; suites: {sorted(suites)} "
                               f"(looked in {[str(d) for d in suite_dirs()]}); injectors: {sorted(_REGISTRY)}")
    return suites[name_or_path]


def load_suite(name_or_path: str) -> dict:
    """Reads and checks a suite YAML (its `imports` are imported); errors name the file."""
    path = suite_path(name_or_path)
    try:
        suite = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        mark = e.problem_mark if isinstance(e, yaml.MarkedYAMLError) else None
        where = f"{path}, line {mark.line + 1}, column {mark.column + 1}" if mark is not None else str(path)
        problem = e.problem if isinstance(e, yaml.MarkedYAMLError) and e.problem else str(e)
        raise AnomalySpecError(f"anomaly suite {where}: invalid YAML: {problem}") from None
    check_suite(suite, f"anomaly suite {path}")
    with _context(f"anomaly suite {path}, imports"):
        for module in suite.get("imports") or []:
            _import(module)
    return suite


def check_suite(suite, where: str) -> None:
    """The suite's structure: known keys with the right types (injector parameters are checked when the
    injectors are built)."""
    if not isinstance(suite, dict):
        raise AnomalySpecError(f"{where} must be a mapping with the keys {sorted(SUITE_FIELDS)}, got {suite!r}")
    unknown = sorted(set(suite) - set(SUITE_FIELDS))
    if unknown:
        raise AnomalySpecError(f"{where} has unknown key(s) {unknown}; a suite accepts: "
                               + "; ".join(f"{k}: {v}" for k, v in SUITE_FIELDS.items()))
    injectors = suite.get("injectors")
    if not isinstance(injectors, dict) or not injectors:
        raise AnomalySpecError(f"{where}: 'injectors' must be {SUITE_FIELDS['injectors']}, got {injectors!r}")
    for name, params in injectors.items():
        if params is not None and not isinstance(params, dict):
            raise AnomalySpecError(f"{where}, injector {name!r}: its parameters must be a mapping such as "
                                   f"{{at_start: 0.3}} (or {{}}), got {params!r}")
    timing = suite.get("timing")
    if timing is not None:
        if not isinstance(timing, dict):
            raise AnomalySpecError(f"{where}: 'timing' is a mapping such as {{approach_radius: 0.1}}, got {timing!r}")
        if set(timing) - set(TIMING_FIELDS):
            raise AnomalySpecError(f"{where}: 'timing' has unknown key(s) {sorted(set(timing) - set(TIMING_FIELDS))}; "
                                   f"it accepts {list(TIMING_FIELDS)}")
    if "nominal_fraction" in suite:
        _probability(suite["nominal_fraction"], f"{where}: nominal_fraction")
    imports = suite.get("imports")
    if imports is not None and not (isinstance(imports, list) and all(isinstance(m, str) for m in imports)):
        raise AnomalySpecError(f"{where}: 'imports' must be {SUITE_FIELDS['imports']}, got {imports!r}")
    if "description" in suite and not isinstance(suite["description"], str):
        raise AnomalySpecError(f"{where}: 'description' must be {SUITE_FIELDS['description']}, "
                               f"got {suite['description']!r}")


class AnomalySchedule:
    """Per episode: one injector drawn from the suite (or none, with `nominal_fraction`)."""

    def __init__(self, injectors: list[AnomalyInjector], weights: list[float] | None = None,
                 nominal_fraction: float = 0.0):
        self.injectors = injectors
        weights = np.asarray(weights if weights is not None else [1.0] * len(injectors), float)
        self.weights = weights / weights.sum() if len(injectors) else weights
        self.nominal_fraction = nominal_fraction
        self.current: AnomalyInjector | None = None
        self._active = False

    @property
    def names(self) -> list[str]:
        return [inj.name for inj in self.injectors]

    @classmethod
    def from_spec(cls, spec: str | list | dict | None) -> AnomalySchedule:
        """`spec`: None/"none"; a suite name or YAML path; "a,b" injector names (optionally
        `module:name`); a list of names or {"type": name, **params}; or a suite dict, whose optional
        `timing` mapping (onset, at_start, duration, approach_radius) applies to every injector that
        does not set its own. A spec that cannot be used raises `AnomalySpecError` naming where and why."""
        if spec is None or spec == "" or spec == "none":
            return cls([])
        if isinstance(spec, str):
            names = [s.strip() for s in spec.split(",") if s.strip()]
            if len(names) == 1 and (Path(names[0]).suffix in (".yaml", ".yml") or names[0] in available_suites()):
                return cls.from_suite(load_suite(names[0]), f"anomaly suite {suite_path(names[0])}")
            known = [n for n in names if n.split(":")[-1] in _REGISTRY or ":" in n]
            if len(known) != len(names):
                unknown = sorted(set(names) - set(known))
                raise AnomalySpecError(f"unknown anomalies {unknown}: not a suite {sorted(available_suites())} "
                                       f"nor an injector {sorted(_REGISTRY)}")
            return cls([make_injector(n) for n in names])
        if isinstance(spec, dict):
            check_suite(spec, "anomaly suite")
            return cls.from_suite(spec, "anomaly suite")
        if not isinstance(spec, list | tuple):
            raise AnomalySpecError(f"anomalies must be a suite name, a YAML path, comma-separated injector "
                                   f"names, a list or a suite mapping, got {spec!r}")
        injectors = []
        for i, item in enumerate(spec):
            item = {"type": item} if isinstance(item, str) else item
            if not isinstance(item, dict) or "type" not in item:
                raise AnomalySpecError(f"anomalies entry {i} must be an injector name or a mapping "
                                       f"{{type: name, **params}}, got {item!r}")
            params = dict(item)
            with _context(f"anomalies entry {i} ({params['type']!r})"):
                injectors.append(make_injector(params.pop("type"), **params))
        return cls(injectors)

    @classmethod
    def from_suite(cls, suite: dict, where: str) -> AnomalySchedule:
        """A checked suite mapping (`check_suite`); errors in its injectors name `where` and the entry."""
        timing = suite.get("timing") or {}
        injectors, weights = [], []
        for name, params in suite["injectors"].items():
            params = {**timing, **(params or {})}
            with _context(f"{where}, injector {name!r}"):
                weight = params.pop("weight", 1.0)
                if not (_is_number(weight) and weight > 0):
                    raise AnomalySpecError(f"weight is how often it is drawn, a number > 0, got {weight!r}")
                injectors.append(make_injector(name, **params))
                weights.append(weight)
        return cls(injectors, weights, float(suite.get("nominal_fraction", 0.0)))

    def end_episode(self, ctx: SceneContext) -> None:
        """Ends an injector still active when its episode stopped, on that episode's scene. Call it before
        the next episode's scene is laid out: ended afterwards, an injector that puts a bowl back would
        put it where the old episode had it, into the new layout (often onto another bowl)."""
        if self.current is not None and self._active:
            self.current.on_end(ctx)
        self.current, self._active = None, False

    def reset(self, rng: np.random.Generator, ctx: SceneContext) -> None:
        """Draws the new episode's injector on its freshly laid-out scene (after `end_episode`)."""
        if self._active:
            raise RuntimeError("AnomalySchedule.reset while the last episode's injector is active: "
                               "call end_episode(ctx) on that episode's scene first")
        self.current = None
        if self.injectors and rng.random() >= self.nominal_fraction:
            self.current = self.injectors[rng.choice(len(self.injectors), p=self.weights)]
            self.current.sample(rng, ctx)
        self.apply_scene(ctx)

    def apply_scene(self, ctx: SceneContext) -> None:
        """Called before physics at every step: starts, advances or ends the episode's injector."""
        inj = self.current
        if inj is None:
            return
        inj.start_if_approached(ctx)
        active = inj.is_active(ctx.time_s)
        if active and not self._active:
            inj.on_start(ctx)
        if active:
            inj.on_step(ctx)
        if self._active and not active:
            inj.on_end(ctx)
        self._active = active

    def apply_images(self, pixels: dict[str, np.ndarray], ctx: SceneContext, rng) -> dict[str, np.ndarray]:
        if self.current is not None and self._active:
            return self.current.image(pixels, ctx, rng)
        return pixels

    def active_label(self, t: float) -> str | None:
        return self.current.name if self.current is not None and self._active else None
