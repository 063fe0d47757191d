import pytest
from lerobot_env_bowl.env import BowlEnv


@pytest.fixture
def make_bowl_env():
    """Builds BowlEnvs and closes their GL contexts afterwards (avoids EGL noise at exit)."""
    envs = []

    def make(**kwargs) -> BowlEnv:
        env = BowlEnv(**kwargs)
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()
