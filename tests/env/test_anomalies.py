import mujoco
import numpy as np
import pytest
from lerobot_env_bowl import scene
from lerobot_env_bowl.anomalies import (
    AnomalyInjector,
    AnomalySchedule,
    available_injectors,
    make_injector,
    register_injector,
)
from lerobot_env_bowl.constants import BOWL_COLOURS

HOLD = np.zeros(7)
ONSET, DURATION, STEPS = 0.5, 1.0, 20  # control at 10 Hz: active for steps 5..14
# The bowl's own injectors: the registry is shared, and other scenes' packages (the door's) register theirs
# in it too when their tests are collected in the same run.
BOWL_INJECTORS = {name: cls for name, cls in available_injectors().items()
                  if cls.__module__.startswith("lerobot_env_bowl")}


def rollout(env, seed):
    obs, info = env.reset(seed=seed)
    frames, labels = [obs["pixels"]], [info]
    for _ in range(STEPS):
        obs, _, _, _, info = env.step(HOLD)
        frames.append(obs["pixels"])
        labels.append(info)
    return frames, labels


@pytest.mark.parametrize("name", sorted(BOWL_INJECTORS))
def test_injector_changes_images_when_and_where_it_says(make_bowl_env, name):
    cls = BOWL_INJECTORS[name]
    spec = [{"type": name, "onset": ONSET, "at_start": 0.0, "duration": DURATION}]
    nominal, _ = rollout(make_bowl_env(), seed=21)
    injected, labels = rollout(make_bowl_env(anomalies=spec), seed=21)
    for t, (a, b, info) in enumerate(zip(nominal, injected, labels, strict=True)):
        active = ONSET <= t / 10 < ONSET + DURATION
        assert info["anomaly"] == active and info["anomaly_type"] == (name if active else ""), t
        for cam in ("wrist", "scene"):
            same = np.array_equal(a[cam], b[cam])
            if t / 10 < ONSET:
                assert same, f"{name} changed {cam} at step {t}, before its onset"
            elif active and cam in cls.cameras:
                assert not same, f"{name} left {cam} unchanged at step {t}"
            elif active and cls.image_space:
                assert same, f"image-space {name} changed {cam}, which it does not claim"
            elif not active and cls.restores and t / 10 >= ONSET + DURATION + 0.2:
                assert same, f"{name} did not restore {cam} at step {t}"


def test_suites_load_and_draw_their_injectors(make_bowl_env):
    paper = AnomalySchedule.from_spec("paper")
    assert set(paper.names) == {"camera_covered", "bowl_covered", "bowl_removed", "bowl_upside_down",
                                "bowl_shaken", "bowl_moved", "motion_blur"}
    assert set(AnomalySchedule.from_spec("all").names) == set(BOWL_INJECTORS)
    env = make_bowl_env(anomalies="paper")
    drawn = set()
    for seed in range(25):
        env.reset(seed=seed)
        inj = env.schedule.current
        assert 0.0 <= inj.onset_s <= 3.0 and 5.0 <= inj.duration_s <= 8.0 or inj.name == "bowl_moved"
        drawn.add(inj.name)
    assert len(drawn) >= 5


def test_a_persistent_anomaly_is_never_removed(make_bowl_env):
    env = make_bowl_env(anomalies="persistent")
    for seed in range(5):
        env.reset(seed=seed)
        inj = env.schedule.current
        assert inj.duration_s == float("inf") and not inj.is_active(inj.onset_s - 0.5)
        assert inj.is_active(inj.onset_s) and inj.is_active(inj.onset_s + 1e6)


def test_approach_radius_brings_a_late_onset_forward_to_the_approach(make_bowl_env):
    """The paper suite's anomalies start while the arm moves towards the bowl, not after it let go."""
    from lerobot_env_bowl.expert import ScriptedExpert

    def onset_and_distance(approach_radius):
        spec = [{"type": "camera_covered", "onset": 6.0, "at_start": 0.0, "duration": 1.0,
                 "approach_radius": approach_radius}]
        env = make_bowl_env(anomalies=spec)
        obs, info = env.reset(seed=3)
        expert = ScriptedExpert(env, seed=3, noise=0.0)
        for step in range(1, 60):
            distance = np.linalg.norm(env.grip_pos[:2] - env.target_bowl_pos[:2])
            obs, _, terminated, _, info = env.step(expert.act(obs))
            if info["anomaly"] or terminated:
                return step, distance, info["anomaly"], env.holding
        return None, None, False, env.holding

    step, distance, started, holding = onset_and_distance(0.10)
    assert started and holding, "the anomaly should begin while the apple is still held"
    assert distance <= 0.10, f"started at step {step}, {distance:.3f} m from the bowl"
    _, _, late_started, _ = onset_and_distance(None)
    assert not late_started, "without approach_radius the 6 s onset comes after the episode ended"
    with pytest.raises(ValueError, match="approach_radius"):
        make_injector("motion_blur", approach_radius=0.0)


def test_suite_timing_applies_to_every_injector_unless_it_sets_its_own():
    spec = {"timing": {"approach_radius": 0.1, "at_start": 0.0},
            "injectors": {"motion_blur": {}, "bowl_covered": {"approach_radius": 0.05}}}
    radii = {inj.name: (inj.approach_radius, inj.at_start) for inj in AnomalySchedule.from_spec(spec).injectors}
    assert radii == {"motion_blur": (0.1, 0.0), "bowl_covered": (0.05, 0.0)}
    assert {inj.approach_radius for inj in AnomalySchedule.from_spec("paper").injectors} == {0.1}
    assert {inj.approach_radius for inj in AnomalySchedule.from_spec("paper_fixed_onset").injectors} == {None}
    with pytest.raises(ValueError, match="timing"):
        AnomalySchedule.from_spec({"timing": [0.1], "injectors": {"motion_blur": {}}})


def test_unknown_names_and_bad_parameters_list_what_exists():
    with pytest.raises(ValueError, match="camera_covered"):
        AnomalySchedule.from_spec("no_such_thing")
    with pytest.raises(ValueError, match=r"accepts \[.*coverage"):
        make_injector("camera_covered", opacity=0.5)
    with pytest.raises(ValueError, match="onset"):
        make_injector("motion_blur", onset=(3.0, 1.0))


def test_custom_injector_by_name(make_bowl_env):
    @register_injector("test_inverted_colours")
    class InvertedColours(AnomalyInjector):
        cameras = ("wrist",)
        image_space = True

        def image(self, pixels, ctx, rng):
            return {**pixels, "wrist": 255 - pixels["wrist"]}

    env = make_bowl_env(anomalies=[{"type": "test_inverted_colours", "at_start": 1.0, "duration": 2.0}])
    obs, info = env.reset(seed=0)
    assert info["anomaly_type"] == "test_inverted_colours"
    clean = make_bowl_env().reset(seed=0)[0]
    np.testing.assert_array_equal(obs["pixels"]["wrist"], 255 - clean["pixels"]["wrist"])


@pytest.mark.parametrize("name", sorted(BOWL_INJECTORS))
def test_an_episode_cut_short_by_termination_leaves_the_next_one_untouched(make_bowl_env, name):
    """An episode that ends while its injector is active (the apple dropped mid-anomaly) must not leak
    into the next: a reused env gives the same frames as a fresh one for the next seed."""
    spec = [{"type": name, "onset": 0.0, "at_start": 1.0, "duration": 5.0}]
    reused = make_bowl_env(anomalies=spec)
    reused.reset(seed=3)
    for _ in range(3):
        reused.step(HOLD)
    assert reused.schedule.active_label(reused.elapsed_s) == name
    fresh = make_bowl_env(anomalies=spec)
    for env in (reused, fresh):
        env.reset(seed=4)
    for t in range(3):
        a, b = reused.step(HOLD)[0]["pixels"], fresh.step(HOLD)[0]["pixels"]
        for cam in ("wrist", "scene"):
            assert np.array_equal(a[cam], b[cam]), f"{name} from the last episode changed {cam} at step {t}"


@pytest.mark.parametrize("name", sorted(n for n, cls in BOWL_INJECTORS.items() if not cls.image_space))
def test_an_anomaly_present_at_the_start_shows_in_the_first_frame(make_bowl_env, name):
    cls = BOWL_INJECTORS[name]
    nominal, _ = make_bowl_env().reset(seed=21)
    injected, info = make_bowl_env(anomalies=[{"type": name, "at_start": 1.0}]).reset(seed=21)
    assert info["anomaly"] and info["anomaly_type"] == name
    for cam in cls.cameras:
        assert not np.array_equal(nominal["pixels"][cam], injected["pixels"][cam]), \
            f"{name} is labelled at step 0 but the first {cam} frame does not show it"


def test_only_an_upside_down_bowl_shows_its_base(make_bowl_env):
    """The unglazed base lies inside the table top under a standing bowl: hiding it changes no pixel of an
    upright scene, and it is what tells a flipped bowl from an upright one."""

    def first_frames(anomalies, show_bases):
        env = make_bowl_env(anomalies=anomalies, target_colour="blue")
        bases = [mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, f"bowl_{c}_base") for c in BOWL_COLOURS]
        env.model.geom_group[bases] = 0 if show_bases else 5  # the renderer draws groups 0-2
        return env.reset(seed=3)[0]["pixels"]

    flipped = [{"type": "bowl_upside_down", "at_start": 1.0}]
    for cam in ("wrist", "scene"):
        assert np.array_equal(first_frames(None, True)[cam], first_frames(None, False)[cam]), cam
        changed = np.any(first_frames(flipped, True)[cam] != first_frames(flipped, False)[cam], axis=-1)
        assert changed.sum() >= 20, f"the flipped bowl's base covers only {changed.sum()} {cam} pixels"


@pytest.mark.parametrize("spec", [{"type": "bowl_moved", "duration": 0.2},
                                  {"type": "bowl_removed", "duration": 0.2, "return_elsewhere": 1.0}])
def test_a_bowl_moved_or_put_back_elsewhere_ends_where_a_nominal_layout_could_put_it(make_bowl_env, spec):
    env = make_bowl_env(anomalies=[{**spec, "at_start": 1.0}])
    for seed in range(12):
        env.reset(seed=seed)
        ctx = env._scene_context()
        before = ctx.body_pos(ctx.target_bowl).copy()
        for _ in range(4):
            env.step(HOLD)
        ctx = env._scene_context()
        bowls = {name: ctx.body_pos(name)[:2] for name in (f"bowl_{c}" for c in BOWL_COLOURS)}
        after = bowls[ctx.target_bowl]
        assert not np.allclose(after, before[:2]), f"seed {seed}: the bowl did not move"
        assert np.all(after >= scene.BOWL_REGION_LOW) and np.all(after <= scene.BOWL_REGION_HIGH), (seed, after)
        gaps = [np.linalg.norm(after - xy) for name, xy in bowls.items() if name != ctx.target_bowl]
        assert min(gaps) >= scene.BOWL_MIN_GAP, (seed, gaps)


def test_the_schedule_refuses_to_start_an_episode_over_an_active_injector(make_bowl_env):
    env = make_bowl_env(anomalies=[{"type": "bowl_removed", "at_start": 1.0}])
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="end_episode"):
        env.schedule.reset(env.np_random, env._scene_context())


LOCALISED = ("bowl_covered", "camera_covered", "distractor", "hand_obstruction")


@pytest.mark.parametrize("name", LOCALISED)
def test_a_localised_injectors_masks_cover_the_pixels_it_changes(make_bowl_env, name):
    spec = [{"type": name, "at_start": 1.0, "duration": 5.0}]
    nominal_env, env = make_bowl_env(image_size=64), make_bowl_env(image_size=64, anomalies=spec)
    nominal_env.reset(seed=4)
    assert not any(m.any() for m in nominal_env.anomaly_masks().values())  # no anomaly: nothing masked
    env.reset(seed=4)
    for _ in range(3):
        nominal, *_ = nominal_env.step(HOLD)
        injected, *_, info = env.step(HOLD)
    assert info["anomaly_type"] == name
    masks = env.anomaly_masks()
    for cam, mask in masks.items():
        assert mask.shape == (64, 64) and mask.dtype == bool
        changed = np.any(nominal["pixels"][cam] != injected["pixels"][cam], axis=-1)
        if cam in BOWL_INJECTORS[name].cameras:
            assert mask.sum() >= 20, f"{name}'s {cam} mask is (nearly) empty"
        if mask.any():  # its pixels are ones the anomaly changed (shadows and reflections change a few more)
            assert changed[mask].mean() > 0.9, cam
    if name == "camera_covered":  # an image-space edit: the mask is exactly what it changed
        changed = np.any(nominal["pixels"]["wrist"] != injected["pixels"]["wrist"], axis=-1)
        np.testing.assert_array_equal(masks["wrist"], changed)
        assert not masks["scene"].any()


@pytest.mark.parametrize("name", sorted(set(BOWL_INJECTORS) - set(LOCALISED)))
def test_an_injector_that_cannot_localise_its_anomaly_reports_no_masks(make_bowl_env, name):
    env = make_bowl_env(image_size=32, anomalies=[{"type": name, "at_start": 1.0, "duration": 5.0}])
    env.reset(seed=4)
    *_, info = env.step(HOLD)
    assert info["anomaly_type"] == name and env.anomaly_masks() is None
