"""Where the door, its handle and the arm's start are, per episode (one draw from the episode's rng)."""

from dataclasses import dataclass

import numpy as np

# Ranges of a nominal episode. The grasp point's world position follows: x = frame_x - 0.085 at yaw 0,
# y = frame_y - 0.40 (the handle sits near the free edge), z = handle_z.
FRAME_X = (0.64, 0.74)
FRAME_Y = (0.27, 0.53)
FRAME_YAW = (-0.15, 0.15)  # radians about the hinge line; negative brings the handle toward the robot
HANDLE_Z = (0.12, 0.30)
START_LOW, START_HIGH = np.array([0.26, -0.15, 0.26]), np.array([0.40, 0.15, 0.40])


@dataclass
class DoorLayout:
    frame_pos: np.ndarray  # the hinge line's foot (the door_frame mocap body), world frame
    frame_yaw: float
    handle_z: float
    start_pos: np.ndarray  # the grip site's start position

    def as_dict(self) -> dict:
        return {"frame_pos": self.frame_pos.tolist(), "frame_yaw": self.frame_yaw, "handle_z": self.handle_z,
                "start_pos": self.start_pos.tolist()}


def sample_layout(rng: np.random.Generator) -> DoorLayout:
    frame = np.array([rng.uniform(*FRAME_X), rng.uniform(*FRAME_Y), 0.0])
    return DoorLayout(frame_pos=frame, frame_yaw=float(rng.uniform(*FRAME_YAW)),
                      handle_z=float(rng.uniform(*HANDLE_Z)), start_pos=rng.uniform(START_LOW, START_HIGH))
