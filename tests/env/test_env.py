import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from lerobot_env_bowl.constants import ACTION_DIM, BOWL_COLOURS, STATE_DIM
from lerobot_env_bowl.expert import ScriptedExpert


def run_expert(env, seed, max_steps=200):
    obs, info = env.reset(seed=seed)
    expert = ScriptedExpert(env, seed=seed)
    for _ in range(max_steps):
        obs, reward, terminated, truncated, info = env.step(expert.act(obs))
        if terminated:
            break
    return info


def test_gymnasium_env_checker_passes(make_bowl_env):
    check_env(make_bowl_env(), skip_render_check=True)


def test_observation_layout_and_task(make_bowl_env):
    env = make_bowl_env()
    obs, info = env.reset(seed=3)
    assert obs["pixels"]["wrist"].shape == (128, 128, 3) and obs["pixels"]["wrist"].dtype == np.uint8
    assert obs["pixels"]["scene"].shape == (128, 128, 3)
    assert obs["agent_pos"].shape == (STATE_DIM,) and obs["agent_pos"].dtype == np.float32
    np.testing.assert_allclose(obs["agent_pos"][:3], env.grip_pos, atol=1e-5)
    assert env.target_colour in env.task_description and env.task_description in info["task"]
    assert info["is_success"] is False and info["anomaly"] is False


def test_fixed_target_colour_makes_a_single_task_scene(make_bowl_env):
    env, free = make_bowl_env(target_colour="blue"), make_bowl_env()
    for seed in range(6):
        env.reset(seed=seed)
        free.reset(seed=seed)
        assert env.target_colour == "blue" and "blue" in env.task_description
        for colour in BOWL_COLOURS:  # only the instruction is fixed, not the scene
            np.testing.assert_array_equal(env.bowl_layout[colour], free.bowl_layout[colour])
    assert {free.reset(seed=s)[1]["task"] for s in range(12)} != {env.reset(seed=s)[1]["task"] for s in range(12)}
    with pytest.raises(ValueError, match="target_colour must be one of"):
        make_bowl_env(target_colour="purple")


def test_same_seed_same_episode(make_bowl_env):
    env_a, env_b = make_bowl_env(), make_bowl_env()
    rng = np.random.default_rng(0)
    actions = rng.uniform(env_a.action_space.low, env_a.action_space.high, size=(15, ACTION_DIM))
    actions[:, 6] = 0.0
    obs_a, _ = env_a.reset(seed=11)
    obs_b, _ = env_b.reset(seed=11)
    for a in actions:
        obs_a, *_ = env_a.step(a)
        obs_b, *_ = env_b.step(a)
    np.testing.assert_array_equal(obs_a["agent_pos"], obs_b["agent_pos"])
    np.testing.assert_array_equal(obs_a["pixels"]["wrist"], obs_b["pixels"]["wrist"])
    other, _ = env_b.reset(seed=12)
    assert not np.array_equal(other["pixels"]["scene"], env_a.reset(seed=11)[0]["pixels"]["scene"])


def test_expert_puts_apple_in_named_bowl(make_bowl_env):
    env = make_bowl_env()
    outcomes = [run_expert(env, seed)["outcome"] for seed in range(5)]
    assert outcomes == ["success"] * 5


def test_wrong_bowl_is_a_failure(make_bowl_env):
    env = make_bowl_env()
    env.reset(seed=4)
    named = env.target_colour
    env.target_colour = next(c for c in BOWL_COLOURS if c != named)  # the expert aims at another bowl
    expert = ScriptedExpert(env, seed=4)
    obs = env._observation()
    for _ in range(200):
        aim = env.target_bowl_pos
        env.target_colour = next(c for c in BOWL_COLOURS if c != named)
        action = expert.act(obs)
        env.target_colour = named  # the env judges against the instruction
        obs, reward, terminated, _, info = env.step(action)
        env.target_colour = next(c for c in BOWL_COLOURS if c != named)
        if terminated:
            break
    env.target_colour = named
    assert np.linalg.norm(env.apple_pos[:2] - aim[:2]) < 0.05
    assert terminated and info["outcome"] == "wrong_bowl" and info["is_success"] is False and reward == 0.0


def test_release_over_table_is_a_failure(make_bowl_env):
    env = make_bowl_env()
    obs, _ = env.reset(seed=5, options={"start_pos": [0.26, 0.0, 0.25]})  # bowls are at x >= 0.40 - rim
    for _ in range(40):
        obs, reward, terminated, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))
        if terminated:
            break
    assert terminated and info["outcome"] == "table" and not info["is_success"]


def test_invalid_actions_are_rejected(make_bowl_env):
    env = make_bowl_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([np.nan, 0, 0, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(6))


def test_actions_are_bounded_per_step(make_bowl_env):
    env = make_bowl_env()
    obs, _ = env.reset(seed=1)
    before = obs["agent_pos"][:3].copy()
    obs, *_ = env.step(np.array([1.0, 0, 0, 0, 0, 0, 0]))
    assert obs["agent_pos"][0] - before[0] < 0.035


def test_lerobot_factory_builds_bowl_env():
    from lerobot.envs.factory import make_env, make_env_config
    from lerobot.envs.utils import preprocess_observation
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    cfg = make_env_config("bowl")
    vec = make_env(cfg, n_envs=1)["bowl"][0]
    try:
        obs, _ = vec.reset(seed=[0])
        assert vec.call("_max_episode_steps") == (200,)
        assert "bowl" in vec.call("task_description")[0]
        batch = preprocess_observation(obs)
        assert batch["observation.images.wrist"].shape == (1, 3, 128, 128)
        assert batch["observation.state"].shape == (1, STATE_DIM)
        obs, reward, terminated, truncated, info = vec.step(np.zeros((1, ACTION_DIM), np.float32))
        assert "is_success" in info
    finally:
        vec.close()


def test_a_regrasped_apple_does_not_change_the_next_episode(make_bowl_env):
    """A re-grasp welds the apple at its new relative pose (model data, which mj_setState does not
    restore); the next episode must still start with the apple where a fresh env holds it."""
    env = make_bowl_env()
    env.reset(seed=5)
    release = np.zeros(7)
    release[6] = 1.0
    for _ in range(3):
        env.step(release)
    assert not env.holding
    # Someone hands the dropped apple back, 1 cm off centre, and the gripper closes on it.
    apple_qpos = env.model.jnt_qposadr[env.model.joint("apple_free").id]
    env.data.qpos[apple_qpos:apple_qpos + 3] = env.grip_pos + [0.01, 0.0, -0.005]
    env.data.qvel[:] = 0
    mujoco.mj_forward(env.model, env.data)
    env.step(np.zeros(7))
    assert env.holding, "the gripper did not close on the handed-back apple"
    reused, _ = env.reset(seed=6)
    fresh, _ = make_bowl_env().reset(seed=6)
    np.testing.assert_array_equal(reused["agent_pos"], fresh["agent_pos"])
    for cam in ("wrist", "scene"):
        np.testing.assert_array_equal(reused["pixels"][cam], fresh["pixels"][cam])
