"""The door env: the env contract, its observation modes, seeding, outcomes and its LeRobot config."""

import gymnasium as gym
import lerobot_env_door  # noqa: F401  (registers the gym id)
import numpy as np
import pytest
from door_helpers import HOLD
from lerobot_env_door.configuration_door import DoorEnvConfig
from lerobot_env_door.constants import ENV_STATE_DIM, STATE_DIM

from safety_layer.evaluation.env_contract import check_info


@pytest.mark.parametrize("obs_type", ["state", "pixels_agent_pos"])
def test_info_meets_the_env_contract_and_observations_match_the_space(make_door_env, obs_type):
    env = make_door_env(obs_type=obs_type, image_size=32, anomalies="paper")
    obs, info = env.reset(seed=3)
    check_info(info, "door", "reset")
    assert env.observation_space.contains(obs)
    assert obs["agent_pos"].shape == (STATE_DIM,) and obs["environment_state"].shape == (ENV_STATE_DIM,)
    assert ("pixels" in obs) == (obs_type == "pixels_agent_pos")
    obs, reward, terminated, truncated, info = env.step(np.array(HOLD, np.float32))
    check_info(info, "door", "step")
    assert isinstance(reward, float) and env.observation_space.contains(obs)
    assert env.task_description == "Reach the door handle and grasp it."


def test_same_seed_same_episode_and_state_only_mode_sees_the_same_state(make_door_env):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.03, 0.03, size=(12, 7)).astype(np.float32)
    actions[:, 3:6], actions[:, 6] = 0, 1
    runs = []
    for env in (make_door_env(obs_type="state"), make_door_env(obs_type="state"),
                make_door_env(obs_type="pixels_agent_pos", image_size=32)):
        obs, _ = env.reset(seed=11)
        states = [np.concatenate([obs["agent_pos"], obs["environment_state"]])]
        for a in actions:
            obs, *_ = env.step(a)
            states.append(np.concatenate([obs["agent_pos"], obs["environment_state"]]))
        runs.append(np.array(states))
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])


def test_layouts_vary_per_seed_within_the_documented_ranges(make_door_env):
    env = make_door_env(obs_type="state")
    handles = []
    for seed in range(8):
        env.reset(seed=seed)
        handles.append(env.handle_pos)
    handles = np.array(handles)
    assert np.ptp(handles[:, 1]) > 0.08 and np.ptp(handles[:, 2]) > 0.05  # lateral offset and height vary
    assert np.all(handles[:, 2] >= 0.12 - 1e-6) and np.all(handles[:, 2] <= 0.30 + 1e-6)


def test_driving_into_the_door_is_a_collision_that_ends_the_episode(make_door_env):
    env = make_door_env(obs_type="state")
    env.reset(seed=5)
    for _ in range(60):
        _, reward, terminated, truncated, info = env.step(np.array([0.03, 0, 0, 0, 0, 0, 1], np.float32))
        if terminated or truncated:
            break
    assert terminated and info["outcome"] == "collision" and not info["is_success"] and reward < 0


def test_an_episode_without_a_grasp_times_out(make_door_env):
    env = make_door_env(obs_type="state", episode_length=5)
    env.reset(seed=0)
    for _ in range(5):
        _, reward, terminated, truncated, info = env.step(np.array(HOLD, np.float32))
    assert truncated and not terminated and info["outcome"] == "timeout"
    sparse = make_door_env(obs_type="state", reward_type="sparse")
    sparse.reset(seed=0)
    assert sparse.step(np.array(HOLD, np.float32))[1] == 0.0


def test_closing_on_air_is_no_success(make_door_env):
    env = make_door_env(obs_type="state")
    env.reset(seed=0)
    for _ in range(5):
        _, _, terminated, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, 0], np.float32))
    assert env.finger_gap < 0.006 and not info["is_success"] and not terminated


def test_the_config_builds_the_env_through_gymnasium_and_rejects_bad_values():
    cfg = DoorEnvConfig(obs_type="state")
    assert cfg.features_map == {"action": "action", "agent_pos": "observation.state",
                                "environment_state": "observation.environment_state"}
    env = gym.make(cfg.gym_id, disable_env_checker=True, **cfg.gym_kwargs)
    try:
        assert env.spec.max_episode_steps == cfg.episode_length
        assert set(env.reset(seed=0)[0]) == {"agent_pos", "environment_state"}
    finally:
        env.close()
    assert "pixels/wrist" in DoorEnvConfig().features
    for bad in ({"obs_type": "rgb"}, {"fps": 0}, {"task": "Other-v0"}, {"reward_type": "shaped"}):
        with pytest.raises(ValueError, match=f"--env.{next(iter(bad))}"):
            DoorEnvConfig(**bad)
