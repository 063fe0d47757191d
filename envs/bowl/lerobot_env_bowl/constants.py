"""Names and layouts shared by the env, the recorder and anyone reading a bowl dataset."""

# observation["agent_pos"] / dataset "observation.state" (float32, 14 values)
STATE_NAMES = [
    "ee_x", "ee_y", "ee_z",            # end-effector (grip site) position in the world frame, metres
    "ee_roll", "ee_pitch", "ee_yaw",   # its orientation, XYZ Euler angles of the grip frame, radians
    "gripper_opening",                 # finger gap, metres (0 closed, ~0.08 fully open)
    "joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6", "joint_7",
]
STATE_DIM = len(STATE_NAMES)

# action (float32, 7 values): relative end-effector motion per control step, and the gripper command
ACTION_NAMES = ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"]
ACTION_DIM = len(ACTION_NAMES)
MAX_TRANSLATION_PER_STEP = 0.03  # metres; |dx|, |dy|, |dz| are clipped to this
MAX_ROTATION_PER_STEP = 0.15     # radians; |droll|, |dpitch|, |dyaw| are clipped to this
GRIPPER_OPEN_THRESHOLD = 0.5     # gripper >= 0.5 means open / release, below means close / hold

CAMERAS = ("wrist", "scene")
MAX_IMAGE_SIZE = 480  # pixels: the height of the scene's offscreen framebuffer, which every camera renders into
BOWL_COLOURS = ("red", "green", "blue")

# Frame labels outside the policy namespaces; the anomaly labels beside it are in safety_layer.labels.
SUCCESS_KEY = "next.success"              # bool (1,): the task is solved at this frame
