"""Names and layouts shared by the door env, its perception, the recorder and anyone reading a door dataset.

The proprio state, the action and the cameras are the bowl scene's (same Panda, same relative
end-effector control), so the layer's `relative_ee` hold and the recorder's features carry over.
"""

from lerobot_env_bowl.constants import (  # noqa: F401  (re-exported: one source of truth for both scenes)
    ACTION_DIM,
    ACTION_NAMES,
    CAMERAS,
    GRIPPER_OPEN_THRESHOLD,
    MAX_IMAGE_SIZE,
    MAX_ROTATION_PER_STEP,
    MAX_TRANSLATION_PER_STEP,
    STATE_DIM,
    STATE_NAMES,
    SUCCESS_KEY,
)

# observation["environment_state"] / dataset "observation.environment_state" (float32, 3 values): where
# the perception module last located the handle's grasp point (world frame, metres); never the true
# position (docs/decisions/0022-door-scene.md).
ENV_STATE_NAMES = ["handle_est_x", "handle_est_y", "handle_est_z"]
ENV_STATE_DIM = len(ENV_STATE_NAMES)

# `obs_type`: what an observation holds. "state" renders nothing (fast RL training); the perception
# estimate is the same in both, since it is computed from the scene, not from the images.
OBS_TYPES = ("pixels_agent_pos", "state")

# Why an episode ended (info["outcome"]); "" while it runs.
OUTCOMES = ("success", "collision", "timeout")
