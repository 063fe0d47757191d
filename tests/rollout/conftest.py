import pytest
from lerobot_robot_bowl_sim import BowlSimConfig
from rollout_kit import IMAGE_SIZE, RecordingSim, ScriptedScorer


@pytest.fixture(scope="module")
def sim():
    """One connected robot per module (connecting settles the scene); each test starts its own episode."""
    robot = RecordingSim(BowlSimConfig(image_size=IMAGE_SIZE, seed=3))
    robot.connect()
    yield robot
    robot.disconnect()


@pytest.fixture
def robot(sim):
    sim.start_episode(3)
    sim.sent, sim.observation_fault = None, None
    return sim


@pytest.fixture
def scorer():
    return ScriptedScorer()
