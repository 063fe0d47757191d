"""SafetyLayer decisions: nominal pass-through, fail-safe cases, budget, and an occluder episode."""

import threading
import time

import numpy as np
import pytest
import torch
from brightness_scorer import BrightnessScorer
from reach_kit import LAYOUT, ReachEnv, lerobot_obs, make_policy, make_processors

from safety_layer.detector import MultiCameraDetector
from safety_layer.evaluation.metrics import episode_metrics, safety_metrics
from safety_layer.evaluation.stats import paired_comparison
from safety_layer.gripper import GripperFilterConfig
from safety_layer.layer import SafetyLayer
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.recovery.ladder import RecoveryConfig, Stage
from safety_layer.step_record import AlarmSource, Decision, FailSafe, Release


def make_layer(detector=None, detection=True, policy=None, **cfg):
    pre, post = make_processors()
    config = SafetyLayerConfig(layout=LAYOUT, detection=detection, frame_shape=[16, 16, 3],
                               recovery=RecoveryConfig(er1_hold_s=1.0, max_resets=0), **cfg)
    det = detector if detector is not None else (BrightnessScorer(threshold=0.9) if detection else None)
    return SafetyLayer.build(policy or make_policy(), pre, post, config, det)


@pytest.fixture
def obs():
    env = ReachEnv()
    return lerobot_obs(env.reset(seed=0)[0])


def test_nominal_step_executes_policy_action_with_filtered_gripper(obs):
    layer = make_layer()
    layer.reset()
    action = layer.select_action(obs)
    rec = layer.records[-1]
    assert action.shape == (1, 4) and rec.fail_safe is None and rec.stage == Stage.NONE
    assert rec.decision == Decision.POLICY_ACTION and rec.alarm_source == AlarmSource.NONE
    # The envelope bounds each translation by the layout's per-step limit, as the env itself clips.
    bounded = np.clip(rec.policy_action[:3], -0.03, 0.03)
    np.testing.assert_allclose(action[0, :3].numpy(), bounded, rtol=1e-6)
    assert rec.clamped == [i for i in range(3) if abs(rec.policy_action[i]) > 0.03]
    assert rec.gripper_raw == 0.0 and rec.gripper_filtered == 0.0 and 0 <= rec.score < 0.9


@pytest.mark.parametrize("corrupt, reason", [
    (lambda o: o.pop("observation.images.wrist"), "missing camera"),
    (lambda o: o.update({"observation.images.wrist": torch.rand(1, 3, 8, 8)}), "!= configured"),
    (lambda o: o.update({"observation.images.wrist": torch.rand(1, 1, 16, 16)}), "has shape"),
    (lambda o: o["observation.images.wrist"].__setitem__((0, 0, 0, 0), float("nan")), "NaN"),
    (lambda o: o.update({"observation.images.wrist": torch.randint(0, 9, (1, 3, 16, 16))}), "dtype"),
])
@pytest.mark.parametrize("concurrent", [True, False])
def test_fail_safe_when_the_frame_cannot_be_judged(obs, corrupt, reason, concurrent):
    layer = make_layer(concurrent_detection=concurrent)
    layer.reset()
    layer.monitor.gripper.reset(prefill=1.0)  # hold must keep the gripper where the filter has it
    corrupt(obs)
    action = layer.select_action(obs)
    rec = layer.records[-1]
    assert rec.fail_safe == FailSafe.BAD_OBSERVATION and reason in rec.fail_safe_detail
    assert rec.decision == Decision.HOLD and "hold still" in rec.event
    assert rec.policy_action is None  # no policy action was executed or recorded
    assert action.tolist() == [[0.0, 0.0, 0.0, 1.0]]


class RaisingScorer(BrightnessScorer):
    def score(self, frames):
        raise RuntimeError("camera buffer is stale")


class SlowScorer(BrightnessScorer):
    def score(self, frames):
        time.sleep(0.05)
        return super().score(frames)


@pytest.mark.parametrize("detector, kind, reason", [
    (RaisingScorer(), FailSafe.DETECTOR_ERROR, "detector raised RuntimeError: camera buffer is stale"),
    (SlowScorer(), FailSafe.DETECTOR_TOO_SLOW, "over the 10 ms budget"),
])
def test_fail_safe_on_detector_exception_and_latency(obs, detector, kind, reason):
    layer = make_layer(detector, detector_budget_periods=0.1)  # 10 ms at 10 fps
    layer.reset()
    action = layer.select_action(obs)
    assert layer.records[-1].fail_safe == kind and reason in layer.records[-1].fail_safe_detail
    assert action.tolist() == [[0.0, 0.0, 0.0, 0.0]]


def test_fail_safe_on_nan_policy_action_with_and_without_detection(obs):
    for detection in (True, False):
        policy = make_policy()
        with torch.no_grad():
            policy.linear.bias[1] = float("nan")
        layer = make_layer(detection=detection, policy=policy)
        layer.reset()
        action = layer.select_action(obs)
        rec = layer.records[-1]
        assert rec.fail_safe == FailSafe.BAD_POLICY_ACTION
        assert rec.fail_safe_detail == "policy emitted a non-finite action"
        assert np.isnan(rec.policy_action[1]) and action.tolist() == [[0.0, 0.0, 0.0, 0.0]]


class SlowPolicyMixin:
    def select_action(self, batch):
        time.sleep(0.05)
        return super().select_action(batch)


def test_concurrent_detection_overlaps_scoring_with_the_policy_and_decides_the_same(obs):
    slow_policy = make_policy()
    slow_policy.__class__ = type("SlowReachPolicy", (SlowPolicyMixin, type(slow_policy)), {})
    step_s, decisions = {}, {}
    for concurrent in (True, False):
        layer = make_layer(SlowScorer(), policy=slow_policy, concurrent_detection=concurrent)
        env = ReachEnv(anomalies="occluder", occluder_start=3, occluder_steps=4)
        run_episode(layer, env, seed=0, max_steps=12)
        layer.close()
        step_s[concurrent] = np.median([r.step_s for r in layer.records if r.policy_action is not None])
        decisions[concurrent] = [(r.stage.name, r.executed_action) for r in layer.records]
    assert decisions[True] == decisions[False]
    assert step_s[False] > 0.095  # 50 ms scoring, then 50 ms policy
    assert step_s[True] < 0.085  # both at once


def test_batch_larger_than_one_is_refused_with_a_hold(obs):
    # A batch is a wiring mistake, but the loop never crashes on it: the step holds and says why.
    layer = make_layer()
    layer.reset()
    batched = {k: torch.cat([v, v]) if isinstance(v, torch.Tensor) else v * 2 for k, v in obs.items()}
    action = layer.select_action(batched)
    rec = layer.records[-1]
    assert rec.fail_safe == FailSafe.BAD_OBSERVATION and "batch of 2" in rec.fail_safe_detail
    assert "batch size 1" in rec.fail_safe_detail and action.tolist() == [[0.0, 0.0, 0.0, 0.0]]


def run_episode(layer, env, seed, max_steps):
    env_obs, info = env.reset(seed=seed)
    layer.reset()
    for _ in range(max_steps):
        action = layer.select_action(lerobot_obs(env_obs))
        env_obs, _, terminated, _, info = env.step(action[0].numpy())
        if terminated:
            return True
    return False


def test_occluder_triggers_er1_then_the_episode_succeeds():
    layer = make_layer(BrightnessScorer(threshold=0.9))
    env = ReachEnv(anomalies="occluder", occluder_start=2, occluder_steps=6)
    assert run_episode(layer, env, seed=0, max_steps=40)
    stages = [r.stage.name for r in layer.records]
    first_alarm = next(i for i, r in enumerate(layer.records) if r.anomaly)
    assert first_alarm == 3  # occluded from step 2, 2-of-2 debounce -> alarm on the 2nd dark frame
    assert stages[first_alarm] == "ER1" and "ER2" not in stages
    assert any("ER1 cleared" in r.event for r in layer.records)
    assert layer.monitor.ladder.attempts[Stage.ER1] == 1 and layer.monitor.ladder.cleared[Stage.ER1] == 1
    # while ER1 held, the executed actions were zero motion although the policy wanted to move
    held = [r for r in layer.records if r.stage.name == "ER1"]
    assert all(r.executed_action[:3] == [0.0, 0.0, 0.0] and r.policy_action is None for r in held)


def test_recovery_steps_count_against_h_max():
    layer = make_layer(BrightnessScorer(threshold=0.9), max_episode_steps=12)
    env = ReachEnv(anomalies="occluder", occluder_start=0, occluder_steps=100)
    assert not run_episode(layer, env, seed=1, max_steps=20)
    recs = layer.records
    assert len(recs) == 20
    assert all(r.fail_safe == FailSafe.BUDGET_SPENT and "budget h_max=12 spent" in r.fail_safe_detail
               for r in recs[12:])
    assert sum(r.stage != Stage.NONE for r in recs[:12]) + sum(r.policy_action is not None for r in recs[:12]) == 12
    assert all(r.executed_action[:3] == [0.0, 0.0, 0.0] for r in recs[12:])


def test_a_fail_safe_during_a_recovery_is_not_counted_as_a_stage_run():
    # The occluder raises the alarm on step 1 (2-of-2 debounce) and ER1 holds from there; on step 4 the
    # wrist frame goes missing: a fail-safe hold while ER1 is the stage, which starts no stage.
    layer = make_layer(BrightnessScorer(threshold=0.9))
    env = ReachEnv(anomalies="occluder", occluder_start=0, occluder_steps=6)
    env_obs, _ = env.reset(seed=0)
    layer.reset()
    for step in range(8):
        obs = lerobot_obs(env_obs)
        if step == 4:
            obs.pop("observation.images.wrist")
        env_obs, *_ = env.step(layer.select_action(obs)[0].numpy())
    records = layer.records
    assert records[1].stage == Stage.ER1 and records[1].stage_started
    assert records[4].fail_safe == FailSafe.BAD_OBSERVATION and records[4].stage == Stage.ER1
    assert not records[4].stage_started and records[4].decision == Decision.HOLD
    n = len(records)
    metrics = episode_metrics(records, [True] * n, {"occluder"}, [0.0] * n, False, 0, None, {}, [False] * n)
    assert metrics["stages_run"] == ["ER1"] and metrics["fail_safe_steps"] == 1


class CountingScorer(BrightnessScorer):
    def __init__(self, **kw):
        super().__init__(**kw)
        self.calls = 0

    def score(self, frames):
        self.calls += 1
        return super().score(frames)


def test_detection_stride_scores_every_nth_idle_frame_and_every_frame_once_a_hit_is_pending():
    scorer = CountingScorer(threshold=0.9)
    layer = make_layer(scorer, detection_stride=3)
    env = ReachEnv(anomalies="occluder", occluder_start=1, occluder_steps=5)
    run_episode(layer, env, seed=0, max_steps=12)
    scored = [r.step for r in layer.records if not np.isnan(r.score)]
    assert scorer.calls == len(scored)
    # The occluder covers frames 1-5 and is first seen on the scheduled frame 3; from that hit on, every
    # frame is scored while the debounce window holds a hit or the ladder recovers.
    assert scored[:3] == [0, 3, 4] and 1 not in scored and 2 not in scored
    first_alarm = next(r.step for r in layer.records if r.anomaly)
    assert first_alarm == 4 and scored[2:] == list(range(4, len(layer.records)))
    assert layer.records[first_alarm].stage.name == "ER1"


class HistoryScorer(BrightnessScorer):
    """Remembers every frame that reached it, scored or only observed, like a temporal detector."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.seen, self.resets = [], 0

    def reset(self):
        self.seen, self.resets = [], self.resets + 1

    def score(self, frames):
        self.seen += ["scored"] * len(frames)
        return super().score(frames)

    def observe(self, views):
        self.seen += ["observed"] * len(views[self.camera_key])


def test_detection_stride_hands_every_skipped_frame_to_the_detector_and_reset_starts_its_history():
    scorer = HistoryScorer(threshold=0.9)
    layer = make_layer(scorer, detection_stride=3)
    for seed in (0, 1):
        run_episode(layer, ReachEnv(), seed=seed, max_steps=9)
        assert scorer.resets == 1 + seed and len(layer.records) >= 4
        assert scorer.seen == ["observed" if step % 3 else "scored" for step in range(len(layer.records))]


class FrameOnlyScorer(HistoryScorer):
    history_keys = ()  # a frame detector: nothing to hand it on a skipped frame


def test_a_detector_that_keeps_no_history_is_handed_no_skipped_frame_but_each_is_still_checked(obs):
    scorer = FrameOnlyScorer(threshold=0.9)
    layer = make_layer(scorer, detection_stride=3)
    run_episode(layer, ReachEnv(), seed=0, max_steps=5)
    assert len(layer.records) == 5 and scorer.seen == ["scored", "scored"]  # steps 0 and 3
    layer.reset()
    layer.select_action(dict(obs))  # scored
    obs["observation.images.wrist"][0, 0, 0, 0] = float("nan")
    action = layer.select_action(obs)  # skipped, and not converted, but checked
    assert "NaN" in layer.records[-1].fail_safe_detail and layer.records[-1].policy_action is None
    assert action[0, :3].abs().sum() == 0.0 and np.isnan(layer.records[-1].score)


class ThreadRecordingPolicyMixin:
    def select_action(self, batch):
        self.threads.append(threading.current_thread().name)
        return super().select_action(batch)


@pytest.mark.parametrize("budget", [None, 5.0])
def test_concurrent_detection_runs_the_policy_inline_on_frames_the_stride_skips(budget):
    """Without a policy watchdog the skipped frames' policy calls stay on the control thread; with one
    every call runs on the policy's worker, so it can be bounded."""
    policy = make_policy()
    policy.__class__ = type("ThreadRecordingPolicy", (ThreadRecordingPolicyMixin, type(policy)), {})
    policy.threads = []
    layer = make_layer(CountingScorer(threshold=0.9), policy=policy, detection_stride=3, concurrent_detection=True,
                       policy_budget_periods=budget)
    run_episode(layer, ReachEnv(), seed=0, max_steps=9)
    layer.close()
    on_worker = [name.startswith("safety-policy") for name in policy.threads]
    assert len(on_worker) == len(layer.records) >= 4
    assert on_worker == [budget is not None or step % 3 == 0 for step in range(len(layer.records))]


def test_detection_stride_still_holds_still_when_a_skipped_frame_is_missing(obs):
    layer = make_layer(CountingScorer(threshold=0.9), detection_stride=3)
    layer.reset()
    layer.select_action(dict(obs))  # step 0 is scored
    obs.pop("observation.images.wrist")
    action = layer.select_action(obs)  # step 1 would be skipped
    assert "missing camera" in layer.records[-1].fail_safe_detail and action.tolist() == [[0.0, 0.0, 0.0, 0.0]]


class SequenceScorer(BrightnessScorer):
    """Scores its frames by a script, one value per call."""

    def __init__(self, scores, **kw):
        super().__init__(**kw)
        self.scores = iter(scores)

    def score(self, frames):
        return np.full(len(frames), next(self.scores), np.float32)


def start_checked(scores, start_threshold=0.5):
    scorer = SequenceScorer(scores, threshold=0.9)
    scorer.start_threshold = start_threshold
    return scorer


def test_the_start_check_raises_the_alarm_on_the_first_frame_and_the_ladder_clears_it_at_the_threshold(obs):
    # Start level 0.5, threshold 0.9: the first frame (0.7) alarms on its own, without the debounce; ER1
    # holds (1 s) and is judged against the all-frames threshold, which 0.7 is under, so it hands back:
    # a layout that is merely unusual costs a pause, not the episode.
    layer = make_layer(start_checked([0.7] * 22))
    layer.reset()
    for _ in range(22):
        layer.select_action(dict(obs))
    records = layer.records
    assert [r.stage.name for r in records] == ["ER1"] * 11 + ["NONE"] * 11
    assert records[0].anomaly and records[0].alarm_source == AlarmSource.START_CHECK and records[0].stage_started
    assert records[0].event.startswith("start check (level 0.500): anomaly -> ER1")
    assert [r.threshold for r in (records[0], records[5], records[11])] == [0.5, 0.9, 0.9]
    assert records[11].policy_action is not None and not any(r.anomaly for r in records[1:])


@pytest.mark.parametrize("start_check", [True, False])
def test_the_start_check_ends_when_the_policy_first_drives_and_comes_back_with_the_next_episode(obs, start_check):
    layer = make_layer(start_checked([0.3] + [0.7] * 5 + [0.7] * 3), start_check=start_check)
    layer.reset()
    for _ in range(6):
        layer.select_action(dict(obs))
    assert all(r.stage.name == "NONE" and r.policy_action is not None for r in layer.records)
    assert layer.records[0].threshold == (0.5 if start_check else 0.9) and layer.records[1].threshold == 0.9
    layer.reset()
    layer.select_action(dict(obs))  # a new episode's first frame, 0.7
    assert layer.records[0].stage.name == ("ER1" if start_check else "NONE")


def test_detection_stride_must_be_positive():
    with pytest.raises(ValueError, match="detection_stride must be >= 1"):
        SafetyLayerConfig(layout=LAYOUT, detection_stride=0)


def two_camera_detector(wrist_unit=0.9, scene_unit=0.9):
    wrist, scene = "observation.images.wrist", "observation.images.scene"
    return MultiCameraDetector({wrist: BrightnessScorer(wrist), scene: BrightnessScorer(scene)},
                               {wrist: wrist_unit, scene: scene_unit}, threshold=1.0, debounce_n=2, debounce_m=2)


def test_a_multi_camera_detector_alarms_on_the_camera_that_sees_the_anomaly():
    layer = make_layer(two_camera_detector())
    env = ReachEnv(anomalies="occluder", occluder_start=2, occluder_steps=6)  # the wrist goes dark
    assert run_episode(layer, env, seed=0, max_steps=40)
    records = layer.records
    first_alarm = next(i for i, r in enumerate(records) if r.anomaly)
    assert first_alarm == 3 and records[first_alarm].stage.name == "ER1"
    for r in records:
        if r.camera_scores:
            assert set(r.camera_scores) == {"observation.images.wrist", "observation.images.scene"}
            assert r.score == max(r.camera_scores.values())
    occluded = records[2].camera_scores
    assert occluded["observation.images.wrist"] >= 1.0 > occluded["observation.images.scene"]
    # The same episode with the wrist's unit so large that its darkness stays below 1: no alarm.
    quiet = make_layer(two_camera_detector(wrist_unit=10.0))
    run_episode(quiet, ReachEnv(anomalies="occluder", occluder_start=2, occluder_steps=6), seed=0, max_steps=40)
    assert not any(r.anomaly for r in quiet.records)


def test_a_multi_camera_detector_holds_still_when_any_camera_is_missing(obs):
    layer = make_layer(two_camera_detector())
    layer.reset()
    obs.pop("observation.images.scene")
    action = layer.select_action(obs)
    assert "missing camera observation.images.scene" in layer.records[-1].fail_safe_detail
    assert action.tolist() == [[0.0, 0.0, 0.0, 0.0]]


def run_gripper_script(layer, obs, gripper_commands):
    """Drives the monitor with policy actions that stand still and command the gripper as scripted."""
    monitor = layer.monitor
    monitor.reset()
    for command in gripper_commands:
        policy_action = torch.tensor([[0.0, 0.0, 0.0, command]]) if monitor.observe(dict(obs)) else None
        monitor.decide(policy_action)
    return monitor.records


def test_a_release_pause_holds_still_with_the_gripper_closed_then_lets_go_without_running_the_policy(obs):
    # The policy says open from step 2 on and the filter opens on step 4: the pause keeps step 4's motion
    # with the gripper closed, holds step 5, and lets go on step 6; the policy drives again from step 7.
    layer = make_layer(release_pause_s=0.2)
    records = run_gripper_script(layer, obs, [0.0, 0.0] + [1.0] * 6)
    assert [r.gripper_filtered for r in records] == [0.0] * 6 + [1.0] * 2
    assert records[4].policy_action is not None and records[4].release == Release.PAUSE_BEGAN
    assert records[4].event.endswith("release pause: hold still for 2 steps, gripper kept closed")
    assert [(r.decision, r.release) for r in records[5:7]] == [(Decision.RELEASE_PAUSE, Release.PAUSING),
                                                               (Decision.RELEASE_PAUSE, Release.LET_GO)]
    assert [r.policy_action for r in records[5:7]] == [None, None]
    assert records[5].executed_action == [0.0, 0.0, 0.0, 0.0] and records[6].executed_action == [0.0, 0.0, 0.0, 1.0]
    assert records[6].event == "release pause over, frames nominal: let go"
    assert records[7].policy_action is not None and records[7].gripper_filtered == 1.0
    # Every frame of the pause is scored, whatever the detection stride.
    layer = make_layer(release_pause_s=0.2, detection_stride=10)
    records = run_gripper_script(layer, obs, [0.0, 0.0] + [1.0] * 6)
    assert [not np.isnan(r.score) for r in records] == [True] + [False] * 4 + [True, True] + [False]
    with pytest.raises(ValueError, match="release_pause_s must be >= 0"):
        SafetyLayerConfig(layout=LAYOUT, release_pause_s=-0.1)


def test_the_stride_counts_the_policy_s_steps_so_a_hold_keeps_it_on_the_frames_a_chunked_policy_plans_on(obs):
    # A policy that plans a chunk of 3 actions on every 3rd call; the release pause holds steps 5 and 6
    # without calling it. Counted in episode steps the stride would then score steps 9, 12, ... while
    # the policy plans on steps 8, 11, ...
    layer = make_layer(release_pause_s=0.2, detection_stride=3)
    monitor, planned, calls = layer.monitor, [], 0
    monitor.reset()
    for step, command in enumerate([0.0, 0.0] + [1.0] * 11):
        acts = monitor.observe(dict(obs))
        if acts:
            if calls % 3 == 0:
                planned.append(step)
            calls += 1
        monitor.decide(torch.tensor([[0.0, 0.0, 0.0, command]]) if acts else None)
    scored = [r.step for r in monitor.records if not np.isnan(r.score)]
    assert [r.policy_action is None for r in monitor.records[5:7]] == [True, True]  # the release pause
    assert planned == [0, 3, 8, 11] and scored == [0, 3, 5, 6, 8, 11]


def test_an_alarm_during_the_release_pause_keeps_the_gripper_closed_and_starts_the_ladder(obs):
    # Frames turn anomalous on step 5, inside the pause; 2 of 2 hits raise the alarm on step 6.
    layer = make_layer(SequenceScorer([0.0] * 5 + [1.0] * 20, threshold=0.9), release_pause_s=0.3)
    records = run_gripper_script(layer, obs, [0.0, 0.0] + [1.0] * 10)
    assert [r.gripper_filtered for r in records] == [0.0] * 12
    assert records[6].anomaly and [r.stage.name for r in records[6:]] == ["ER1"] * 6
    assert records[6].release == Release.ENDED_BY_ALARM and records[6].decision == Decision.RECOVERY_MOTION
    assert records[6].event.startswith("release pause alarm: anomaly -> ER1")
    assert not layer.monitor.release_pausing  # the ladder ended the pause: the policy must ask again


def test_a_gripper_that_starts_open_is_neither_closed_nor_paused_when_the_policy_keeps_it_open(obs):
    # The door's Panda starts open: from a closed start the filter would close it for two steps, then
    # open it and begin a release pause. With start_command it stays open and the policy drives throughout.
    layer = make_layer(release_pause_s=0.2, gripper=GripperFilterConfig(start_command=1.0))
    records = run_gripper_script(layer, obs, [1.0] * 8)
    assert [r.gripper_filtered for r in records] == [1.0] * 8
    assert all(r.release == Release.NONE and r.policy_action is not None for r in records)
    layer = make_layer(release_pause_s=0.2)  # the closed start, for contrast
    assert Release.PAUSE_BEGAN in [r.release for r in run_gripper_script(layer, obs, [1.0] * 8)]


class OpeningPolicyMixin:
    """Says open on every step and counts its calls."""

    calls = 0

    def select_action(self, batch):
        type(self).calls += 1
        action = super().select_action(batch).clone()
        action[:, LAYOUT.gripper_action_index] = 1.0
        return action


@pytest.mark.parametrize("concurrent", [True, False])
def test_the_policy_is_not_run_during_a_release_pause_with_or_without_concurrent_detection(obs, concurrent):
    policy = make_policy()
    policy.__class__ = type("OpeningReachPolicy", (OpeningPolicyMixin, type(policy)), {"calls": 0})
    layer = make_layer(policy=policy, concurrent_detection=concurrent, release_pause_s=0.2)
    layer.reset()
    for _ in range(6):
        layer.select_action(dict(obs))
    layer.close()
    # Steps 0-2 run the policy (the filter opens on step 2), steps 3-4 pause, step 5 runs it again.
    assert type(policy).calls == 4
    assert [r.gripper_filtered for r in layer.records] == [0.0] * 4 + [1.0] * 2


def test_release_pauses_and_those_an_alarm_ended_are_counted_and_paired_runs_are_checked_up_to_the_pause(obs):
    def episode(scores, seed, pause_s=0.3, opens_from=2):
        layer = make_layer(SequenceScorer(scores, threshold=0.9), release_pause_s=pause_s)
        records = run_gripper_script(layer, obs, [0.0] * opens_from + [1.0] * 8)
        released = [r.gripper_filtered == 1.0 for r in records]
        n = len(records)
        return episode_metrics(records, [False] * n, set(), [0.0] * n, any(released), seed, None, {}, released)

    let_go, stopped = episode([0.0] * 10, seed=0), episode([0.0] * 5 + [1.0] * 5, seed=1)
    assert (let_go["release_pauses"], let_go["release_pause_alarms"], let_go["first_alarm_step"]) == (1, 0, None)
    assert (let_go["first_let_go_step"], let_go["first_release_step"]) == (4, 7)
    assert (stopped["release_pauses"], stopped["release_pause_alarms"]) == (1, 1)
    metrics = safety_metrics([let_go, stopped], ladder=None)
    assert (metrics["release_pauses"], metrics["release_pause_alarms"]) == (2, 1)
    # Without the pause the episode lets go on the step the paused one began its pause: paired alike.
    unpaused = episode([0.0] * 10, seed=0, pause_s=0.0)
    assert unpaused["first_release_step"] == 4 and unpaused["release_pauses"] == 0
    assert {k: paired_comparison([unpaused], [let_go])[k] for k in ("untouched", "untouched_differing")} == \
        {"untouched": 1, "untouched_differing": 0}
    # A policy that asked to let go a step later was not replayed alike.
    later = episode([0.0] * 11, seed=0, opens_from=3)
    assert paired_comparison([unpaused], [later])["untouched_differing"] == 1


class StateConditionedScorer(BrightnessScorer):
    """A scorer that, like a state-conditioned temporal member, also judges the robot state."""

    state_keys = ("observation.state",)

    def __init__(self, **kw):
        super().__init__(threshold=0.9, **kw)
        self.seen = []

    def score_views(self, views):
        self.seen.append(views["observation.state"])
        return super().score_views(views)


def test_a_detector_that_judges_the_state_gets_it_and_holds_still_when_it_is_not_finite(obs):
    detector = StateConditionedScorer()
    layer = make_layer(detector)
    layer.reset()
    layer.select_action(obs)
    state = obs["observation.state"].numpy().reshape(1, -1)
    assert layer.records[-1].fail_safe is None and detector.seen[-1].dtype == np.float64
    np.testing.assert_array_equal(detector.seen[-1], state)
    obs["observation.state"][0, -1] = float("nan")  # not an end-effector index: only the detector reads it
    action = layer.select_action(obs)
    assert "observation.state holds NaN or inf" in layer.records[-1].fail_safe_detail
    assert action.tolist() == [[0.0, 0.0, 0.0, 0.0]]
