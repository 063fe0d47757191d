import os

# Before anything imports mujoco or huggingface_hub: headless rendering, and no hub access in tests.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ["HF_HUB_OFFLINE"] = "1"
