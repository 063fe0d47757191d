"""LeRobot `RobotConfig` for the simulated bowl robot: `--robot.type=bowl_sim` in lerobot-rollout,
lerobot-record and safety-rollout."""

from dataclasses import dataclass

from lerobot.robots.config import RobotConfig
from lerobot_env_bowl.constants import BOWL_COLOURS, MAX_IMAGE_SIZE


@RobotConfig.register_subclass("bowl_sim")
@dataclass(kw_only=True)
class BowlSimConfig(RobotConfig):
    # Control periods per second: each `send_action` advances the simulation by one (match --fps).
    fps: int = 30
    # Side of the square wrist and scene camera images, pixels.
    image_size: int = 128
    # An anomaly suite of lerobot_env_bowl (a shipped suite name such as `paper`, a YAML path, or
    # comma-separated injector names); None: nominal episodes.
    anomalies: str | None = None
    # Seeds the first episode's scene and anomaly draw; `BowlSim.start_episode(seed)` seeds later ones.
    seed: int = 0
    # None: a random target bowl per episode; "red" / "green" / "blue": always that one.
    target_colour: str | None = None

    def __post_init__(self):
        super().__post_init__()
        if not 1 <= self.fps <= 500:
            raise ValueError(f"--robot.fps={self.fps}: give 1..500 control periods per second (physics runs at 500)")
        if not 1 <= self.image_size <= MAX_IMAGE_SIZE:
            raise ValueError(f"--robot.image_size={self.image_size}: give 1..{MAX_IMAGE_SIZE} pixels")
        if self.target_colour is not None and self.target_colour not in BOWL_COLOURS:
            raise ValueError(f"--robot.target_colour={self.target_colour!r}: use one of {list(BOWL_COLOURS)} or "
                             "leave it unset")
