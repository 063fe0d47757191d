"""The handle estimate: accurate when the handle is seen, wrong or stale under anomalies, and repaired by
a fresh fix once the arm is still (docs/decisions/0022-door-scene.md)."""

import numpy as np
from door_helpers import HOLD, run_until
from lerobot_env_door.perception import SPURIOUS_M

MOVE = np.array([0.0, 0.0, 0.01, 0, 0, 0, 1.0], np.float32)  # 1 cm per step: never still


def error(env, obs) -> float:
    return float(np.linalg.norm(obs["environment_state"] - env.handle_pos))


def test_a_nominal_estimate_is_a_fresh_fix_within_a_centimetre(make_door_env):
    env = make_door_env(obs_type="state")
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        assert env.perception.last_fix.kind == "handle" and error(env, obs) < 0.01
        assert not np.array_equal(obs["environment_state"], env.handle_pos.astype(np.float32))  # noisy


def test_an_occluded_handle_gives_a_fix_on_the_occluder_until_it_is_removed(make_door_env):
    env = make_door_env(obs_type="state", anomalies=[{"type": "handle_occluded", "at_start": 1.0, "duration": 0.5}])
    obs, info = env.reset(seed=2)
    assert info["anomaly"] and env.perception.last_fix.kind == "foreign" and error(env, obs) > 0.015
    obs, info = run_until(env, lambda e: not e.schedule.active_label(e.elapsed_s))
    obs, _, *_ = env.step(np.array(HOLD, np.float32))  # still, the towel gone: a fresh fix
    assert not info["anomaly"] and env.perception.last_fix.kind == "handle" and error(env, obs) < 0.01


def test_a_door_moved_while_the_arm_moves_leaves_a_stale_estimate_until_the_arm_is_still(make_door_env):
    env = make_door_env(obs_type="state", anomalies=[{"type": "door_moved", "at_start": 1.0, "duration": 0.3}])
    obs, _ = env.reset(seed=4)
    before = obs["environment_state"].copy()
    for _ in range(5):  # the door moves (0.3 s) while the arm rises
        obs, *_ = env.step(MOVE)
    np.testing.assert_array_equal(obs["environment_state"], before)
    assert error(env, obs) > 0.05
    obs, *_ = env.step(np.array(HOLD, np.float32))
    assert error(env, obs) < 0.01


def test_a_covered_wrist_camera_gives_a_spurious_fix_and_recovers_after(make_door_env):
    env = make_door_env(obs_type="state", anomalies=[{"type": "camera_covered", "at_start": 1.0, "duration": 0.5}])
    obs, info = env.reset(seed=1)
    assert info["anomaly"] and env.perception.last_fix.kind == "spurious"
    assert SPURIOUS_M[0] - 0.001 <= error(env, obs) <= SPURIOUS_M[1] + 0.001
    obs, info = run_until(env, lambda e: not e.schedule.active_label(e.elapsed_s))
    obs, *_ = env.step(np.array(HOLD, np.float32))
    assert error(env, obs) < 0.01


def test_the_estimate_is_not_refreshed_while_the_arm_moves(make_door_env):
    env = make_door_env(obs_type="state")
    obs, _ = env.reset(seed=0)
    first = obs["environment_state"].copy()
    for _ in range(3):
        obs, *_ = env.step(MOVE)
    np.testing.assert_array_equal(obs["environment_state"], first)
    obs, *_ = env.step(np.array(HOLD, np.float32))
    assert not np.array_equal(obs["environment_state"], first)  # a new, independently noisy fix
