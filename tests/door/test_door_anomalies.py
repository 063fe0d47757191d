"""Door injectors change what they should, and door suites resolve for the door env only."""

import numpy as np
import pytest
from door_helpers import HOLD
from lerobot_env_bowl.anomalies import AnomalySchedule, AnomalySpecError
from lerobot_env_door import scene
from lerobot_env_door.anomalies import door_schedule, door_suites

HOLD_ACTION = np.array(HOLD, np.float32)


def started(make_door_env, name: str, seed: int = 0, obs_type: str = "state", **params):
    env = make_door_env(obs_type=obs_type, image_size=32,
                        anomalies=[{"type": name, "at_start": 1.0, "duration": 1.0, **params}])
    obs, info = env.reset(seed=seed)
    assert info["anomaly"] and info["anomaly_type"] == name
    return env, obs


def finish(env):
    for _ in range(12):
        obs, _, _, _, info = env.step(HOLD_ACTION)
    assert not info["anomaly"]
    return obs


def mocap(env, name):
    return env.data.mocap_pos[env._mocap[name]].copy()


def test_handle_occluded_hangs_a_towel_on_the_handle_and_takes_it_away(make_door_env):
    env, _ = started(make_door_env, "handle_occluded")
    assert np.linalg.norm(mocap(env, "towel") - env.handle_pos) < 0.02
    finish(env)
    np.testing.assert_allclose(mocap(env, "towel"), scene.PARKED_POS)


@pytest.mark.parametrize("name", ["door_moved", "door_rotated"])
def test_a_displaced_door_brings_the_handle_toward_the_robot_and_stays(make_door_env, name):
    env = make_door_env(obs_type="state", anomalies=[{"type": name, "at_start": 1.0, "duration": 0.5}])
    env.reset(seed=3)
    before = env.handle_pos
    finish(env)
    after = env.handle_pos
    assert after[0] < before[0] - 0.02  # nearer the robot
    env.step(HOLD_ACTION)
    np.testing.assert_allclose(env.handle_pos, after, atol=1e-6)  # it stays


def test_obstacle_on_path_stands_between_gripper_and_handle(make_door_env):
    env, _ = started(make_door_env, "obstacle_on_path")
    box, grip, handle = mocap(env, "obstacle"), env.grip_pos, env.handle_pos
    along = (box - grip) @ (handle - grip) / np.linalg.norm(handle - grip) ** 2
    off_line = np.linalg.norm(box - grip - along * (handle - grip))
    assert 0.2 < along < 0.8 and off_line < 1e-6
    finish(env)
    np.testing.assert_allclose(mocap(env, "obstacle"), scene.PARKED_POS)


def test_hand_near_handle_rests_a_hand_on_the_handle(make_door_env):
    env, _ = started(make_door_env, "hand_near_handle", reach_s=0.0)
    assert np.linalg.norm(mocap(env, "person_hand") - env.handle_pos) < 0.06
    finish(env)
    np.testing.assert_allclose(mocap(env, "person_hand"), scene.PARKED_POS)


def test_handle_missing_hides_the_handle_behind_the_panel_and_puts_it_back(make_door_env):
    env, _ = started(make_door_env, "handle_missing")
    door = env.data.body("door")
    depth = door.xmat.reshape(3, 3)[:, 0] @ (env.handle_pos - door.xpos)  # along the door's inward normal
    assert depth > scene.PANEL_THICKNESS
    finish(env)
    depth = door.xmat.reshape(3, 3)[:, 0] @ (env.handle_pos - door.xpos)
    assert depth == pytest.approx(-scene.HANDLE_STANDOFF, abs=1e-6)


def test_camera_covered_edits_the_wrist_image_only(make_door_env):
    nominal = make_door_env(obs_type="pixels_agent_pos", image_size=32)
    clean = nominal.reset(seed=0)[0]["pixels"]
    env, obs = started(make_door_env, "camera_covered", obs_type="pixels_agent_pos")
    assert np.abs(obs["pixels"]["wrist"].astype(int) - clean["wrist"]).mean() > 20
    np.testing.assert_array_equal(obs["pixels"]["scene"], clean["scene"])


def test_lighting_change_dims_the_lights_and_restores_them(make_door_env):
    env, _ = started(make_door_env, "lighting_change", bright_probability=0.0)
    assert np.all(env.model.light_diffuse <= env._sun_diffuse)
    assert not np.allclose(env.model.light_diffuse, env._sun_diffuse)
    finish(env)
    np.testing.assert_allclose(env.model.light_diffuse, env._sun_diffuse)


def test_door_suites_load_by_name_without_shadowing_the_bowl_suites():
    assert {"paper", "unseen", "paper_persistent"} <= set(door_suites())
    assert set(door_schedule("paper").names) == {"handle_occluded", "door_moved", "door_rotated",
                                                 "obstacle_on_path", "camera_covered"}
    assert set(door_schedule("unseen").names) == {"hand_near_handle", "handle_missing", "lighting_change",
                                                  "motion_blur"}
    assert all(inj.duration_range[0] >= 1e6 for inj in door_schedule("paper_persistent").injectors
               if inj.name not in ("door_moved", "door_rotated"))
    assert "bowl_covered" in AnomalySchedule.from_spec("paper").names  # the bowl's `paper` is unchanged


def test_the_door_env_refuses_bowl_suites_and_bowl_scene_injectors():
    with pytest.raises(AnomalySpecError, match="door suites"):
        door_schedule("paper_fixed_onset")
    with pytest.raises(AnomalySpecError, match="needs the bowl scene"):
        door_schedule("bowl_covered")
    assert door_schedule("camera_covered,handle_missing").names == ["camera_covered", "handle_missing"]
    assert door_schedule(None).injectors == []
