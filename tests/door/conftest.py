import pytest

pytest.importorskip("lerobot_env_door")

from lerobot_env_door.env import DoorEnv  # noqa: E402


@pytest.fixture
def make_door_env():
    """Builds DoorEnvs and closes their GL contexts afterwards (avoids EGL noise at exit)."""
    envs = []

    def make(**kwargs) -> DoorEnv:
        env = DoorEnv(**kwargs)
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()
