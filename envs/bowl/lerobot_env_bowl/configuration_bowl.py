"""LeRobot `EnvConfig` for the bowl scene: `--env.type=bowl` in lerobot-eval, lerobot-train, safety-eval."""

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_env_bowl.constants import ACTION_DIM, BOWL_COLOURS, CAMERAS, MAX_IMAGE_SIZE, STATE_DIM

GYM_NAMESPACE = "lerobot_env_bowl"
GYM_TASK = "BowlPlace-v0"


@EnvConfig.register_subclass("bowl")
@dataclass
class BowlEnvConfig(EnvConfig):
    task: str | None = GYM_TASK
    fps: int = 10
    episode_length: int = 200
    image_size: int = 128
    render_size: int = 256
    # An anomaly suite (name of a suite shipped in lerobot_env_bowl/suites, or a YAML path) or comma-separated injector names; None = nominal.
    anomalies: str | None = None
    # "train" phrasings, or "heldout" ones never used in recorded data (to test instruction generalisation).
    phrasings: str = "train"
    # None: a random target bowl per episode; "red"/"green"/"blue": always that bowl (single task).
    target_colour: str | None = None
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        self.check()
        if not self.features:
            self.features = {
                ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,)),
                "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
                **{f"pixels/{cam}": PolicyFeature(type=FeatureType.VISUAL, shape=(self.image_size, self.image_size, 3))
                   for cam in CAMERAS},
            }
        if not self.features_map:
            self.features_map = {
                ACTION: ACTION,
                "agent_pos": OBS_STATE,
                **{f"pixels/{cam}": f"observation.images.{cam}" for cam in CAMERAS},
            }

    def check(self) -> None:
        """Ranges and choices, checked when the config is parsed: a bad `--env.*` value fails before any
        env, policy or dataset is built."""
        physics_hz = 500  # the scene's 2 ms physics step; a control step spans at least one
        _check_int("--env.fps", self.fps, 1, physics_hz, "control steps per second")
        _check_int("--env.episode_length", self.episode_length, 1, None, "control steps")
        _check_int("--env.image_size", self.image_size, 1, MAX_IMAGE_SIZE, "pixels (the policy's camera images)")
        _check_int("--env.render_size", self.render_size, 1, MAX_IMAGE_SIZE, "pixels (the video frames)")
        if self.task != GYM_TASK:
            raise ValueError(f"--env.task={self.task!r}: the bowl env has one task, {GYM_TASK!r}")
        if self.phrasings not in ("train", "heldout"):
            raise ValueError(f"--env.phrasings={self.phrasings!r}: use 'train' or 'heldout'")
        if self.target_colour is not None and self.target_colour not in BOWL_COLOURS:
            raise ValueError(f"--env.target_colour={self.target_colour!r}: use one of {list(BOWL_COLOURS)}, or "
                             "leave it unset for a random target bowl per episode")

    @property
    def package_name(self) -> str:
        return GYM_NAMESPACE

    @property
    def gym_id(self) -> str:
        return f"{GYM_NAMESPACE}/{self.task}"

    @property
    def gym_kwargs(self) -> dict:
        return {
            "image_size": self.image_size,
            "control_hz": self.fps,
            "render_size": self.render_size,
            "anomalies": self.anomalies,
            "phrasings": self.phrasings,
            "target_colour": self.target_colour,
            "max_episode_steps": self.episode_length,
        }


def _check_int(flag: str, value, low: int, high: int | None, unit: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low or (high is not None and value > high):
        bounds = f"from {low} to {high}" if high is not None else f">= {low}"
        raise ValueError(f"{flag}={value!r}: must be a whole number of {unit} {bounds}")
