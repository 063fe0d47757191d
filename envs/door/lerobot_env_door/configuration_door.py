"""LeRobot `EnvConfig` for the door scene: `--env.type=door` in lerobot-eval, lerobot-train, safety-eval."""

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from lerobot_env_bowl.configuration_bowl import _check_int

from lerobot_env_door.constants import (
    ACTION_DIM,
    CAMERAS,
    ENV_STATE_DIM,
    MAX_IMAGE_SIZE,
    OBS_TYPES,
    STATE_DIM,
)

GYM_NAMESPACE = "lerobot_env_door"
GYM_TASK = "DoorHandle-v0"


@EnvConfig.register_subclass("door")
@dataclass
class DoorEnvConfig(EnvConfig):
    task: str | None = GYM_TASK
    fps: int = 10
    episode_length: int = 150
    image_size: int = 128
    render_size: int = 256
    # An anomaly suite (a name shipped in lerobot_env_door/suites, or a YAML path) or comma-separated
    # injector names; None = nominal.
    anomalies: str | None = None
    # "pixels_agent_pos": both cameras, the proprio state and the handle estimate; "state": no
    # rendering at all (RL training), the same state and estimate.
    obs_type: str = "pixels_agent_pos"
    # "dense": progress toward the handle, +10 on a grasp, -5 on a collision; "sparse": 1 on a grasp.
    reward_type: str = "dense"
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        self.check()
        cameras = CAMERAS if self.obs_type == "pixels_agent_pos" else ()
        if not self.features:
            self.features = {
                ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,)),
                "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
                "environment_state": PolicyFeature(type=FeatureType.ENV, shape=(ENV_STATE_DIM,)),
                **{f"pixels/{cam}": PolicyFeature(type=FeatureType.VISUAL, shape=(self.image_size, self.image_size, 3))
                   for cam in cameras},
            }
        if not self.features_map:
            self.features_map = {
                ACTION: ACTION,
                "agent_pos": OBS_STATE,
                "environment_state": OBS_ENV_STATE,
                **{f"pixels/{cam}": f"observation.images.{cam}" for cam in cameras},
            }

    def check(self) -> None:
        """Ranges and choices, checked when the config is parsed (as the bowl's)."""
        physics_hz = 200  # the scene's 5 ms physics step; a control step spans at least one
        _check_int("--env.fps", self.fps, 1, physics_hz, "control steps per second")
        _check_int("--env.episode_length", self.episode_length, 1, None, "control steps")
        _check_int("--env.image_size", self.image_size, 1, MAX_IMAGE_SIZE, "pixels (the policy's camera images)")
        _check_int("--env.render_size", self.render_size, 1, MAX_IMAGE_SIZE, "pixels (the video frames)")
        if self.task != GYM_TASK:
            raise ValueError(f"--env.task={self.task!r}: the door env has one task, {GYM_TASK!r}")
        if self.obs_type not in OBS_TYPES:
            raise ValueError(f"--env.obs_type={self.obs_type!r}: use one of {list(OBS_TYPES)}")
        if self.reward_type not in ("dense", "sparse"):
            raise ValueError(f"--env.reward_type={self.reward_type!r}: use 'dense' or 'sparse'")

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
            "obs_type": self.obs_type,
            "reward_type": self.reward_type,
            "episode_length": self.episode_length,
            "max_episode_steps": self.episode_length,
        }
