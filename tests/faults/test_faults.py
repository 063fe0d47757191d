"""One test per fault a deployment meets: the step holds still with a named reason (0 crashes, 0
fail-open), and the nominal frames after it are judged and acted on normally."""

import time

import numpy as np
import pytest
import torch
from fault_kit import WRIST, Episode, assert_hold, assert_recovers, make_fault_layer

from safety_layer.step_record import Decision, FailSafe


@pytest.fixture
def layer():
    layer = make_fault_layer()
    yield layer
    for switch in (layer.policy.switch, layer.preprocessor.switch, layer.postprocessor.switch,
                   layer.monitor.detector.switch):
        switch.release()
    layer.close()


@pytest.fixture
def episode(layer) -> Episode:
    episode = Episode(layer)
    assert_recovers(episode, steps=2)  # warm: the policy's first, unbounded call is behind us
    return episode


BAD_OBS, DET_ERR, DET_SLOW = FailSafe.BAD_OBSERVATION, FailSafe.DETECTOR_ERROR, FailSafe.DETECTOR_TOO_SLOW
STATE = "observation.state"


def _set(key, value):
    def corrupt(obs):
        obs[key] = value
        return obs
    return corrupt


def _edit(key, fn):
    def corrupt(obs):
        obs[key] = fn(obs[key])
        return obs
    return corrupt


def _drop(key):
    def corrupt(obs):
        obs.pop(key)
        return obs
    return corrupt


def _nan_at(key, index, value=float("nan")):
    def corrupt(obs):
        obs[key] = obs[key].clone()
        obs[key][index] = value
        return obs
    return corrupt


OBSERVATION_FAULTS = {
    "frame missing": (_drop(WRIST), BAD_OBS, "missing camera"),
    "frame NaN": (_nan_at(WRIST, (0, 0, 3, 3)), BAD_OBS, "NaN/inf"),
    "frame +Inf": (_nan_at(WRIST, (0, 1, 3, 3), float("inf")), BAD_OBS, "NaN/inf"),
    "frame -Inf": (_nan_at(WRIST, (0, 2, 3, 3), float("-inf")), BAD_OBS, "NaN/inf"),
    "frame int64": (_edit(WRIST, lambda f: (f * 255).to(torch.int64)), BAD_OBS, "dtype"),
    "frame bool": (_edit(WRIST, lambda f: f > 0.5), BAD_OBS, "dtype"),
    "frame complex": (_edit(WRIST, lambda f: f.to(torch.complex64)), BAD_OBS, "dtype"),
    "frame bfloat16": (_edit(WRIST, lambda f: f.to(torch.bfloat16)), BAD_OBS, "camera"),
    "frame one channel": (_edit(WRIST, lambda f: f[:, :1]), BAD_OBS, "has shape"),
    "frame wrong size": (_edit(WRIST, lambda f: f[:, :, :8, :8]), BAD_OBS, "!= configured"),
    "frame empty": (_edit(WRIST, lambda f: f[:, :, :0, :0]), BAD_OBS, "camera"),
    "frame 2-D": (_edit(WRIST, lambda f: f[0, 0]), BAD_OBS, "has shape"),
    "frame batch of 2": (_edit(WRIST, lambda f: torch.cat([f, f])), BAD_OBS, "has shape"),
    "frame huge values": (_edit(WRIST, lambda f: f * 1e6), BAD_OBS, "outside [0, 1]"),
    "frame negative": (_edit(WRIST, lambda f: f - 2.0), BAD_OBS, "outside [0, 1]"),
    "frame is None": (_set(WRIST, None), BAD_OBS, "camera"),
    "frame is a string": (_set(WRIST, "frame.png"), BAD_OBS, "camera"),
    "state missing": (_drop(STATE), BAD_OBS, "missing observation.state"),
    "state NaN": (_nan_at(STATE, (0, 1)), BAD_OBS, "non-finite"),
    "state Inf": (_nan_at(STATE, (0, 2), float("inf")), BAD_OBS, "non-finite"),
    "state too short": (_edit(STATE, lambda s: s[:, :2]), BAD_OBS, "has 2 values"),
    "state empty": (_edit(STATE, lambda s: s[:, :0]), BAD_OBS, "has 0 values"),
    "state batch of 2": (_edit(STATE, lambda s: torch.cat([s, s])), BAD_OBS, "batch of 2"),
    "state 3-D": (_edit(STATE, lambda s: s[None, None]), BAD_OBS, "shape"),
    "state text": (_set(STATE, np.array(["x", "y", "z", "g"])), BAD_OBS, "not numeric"),
    "state ragged": (_set(STATE, [[0.1, 0.2], [0.3]]), BAD_OBS, "not numeric"),
    "state complex": (_edit(STATE, lambda s: s.to(torch.complex64) * 1j), BAD_OBS, "not numeric"),
}


@pytest.mark.parametrize("fault", list(OBSERVATION_FAULTS))
def test_malformed_observation_holds_then_judges_normally(episode, fault):
    corrupt, kind, detail = OBSERVATION_FAULTS[fault]
    assert_hold(episode.step(corrupt(episode.obs())), kind, detail)
    assert_recovers(episode)


def test_observation_that_is_not_a_dict_holds(episode):
    assert_hold(episode.step(None), BAD_OBS, "not a dict")
    assert_recovers(episode)


def test_stale_frames_while_the_arm_moves_hold_after_three(episode):
    frozen = episode.obs()[WRIST]
    records = []
    for _ in range(4):
        obs = episode.obs()
        obs[WRIST] = frozen.clone()  # the driver keeps returning its last frame
        records.append(episode.step(obs))
    assert records[0].fail_safe is None  # the frame it froze on is fresh
    assert all(r.stale_cameras == [WRIST] for r in records[1:3]) and records[2].fail_safe is None
    assert_hold(records[3], FailSafe.STALE_INPUT, "returned the same frame 3 times")
    assert_recovers(episode)  # a new frame


@pytest.mark.parametrize("times, detail", [
    ([1.0, 1.0], "does not advance"), ([2.0, 1.5], "does not advance"), ([1.0, float("nan")], "is nan"),
    ([1.0, "noon"], "not a number"),
])
def test_timestamp_that_does_not_advance_holds(episode, times, detail):
    first = episode.obs()
    first["timestamp"] = torch.tensor([times[0]])
    assert episode.step(first).fail_safe is None
    second = episode.obs()
    second["timestamp"] = times[1] if isinstance(times[1], str) else torch.tensor([times[1]])
    assert_hold(episode.step(second), FailSafe.STALE_INPUT, detail)
    later = episode.obs()
    later["timestamp"] = torch.tensor([times[0] + 1.0])
    assert episode.step(later).fail_safe is None
    assert_recovers(episode)


DETECTOR_FAULTS = {
    "raises": ("raise", DET_ERR, "detector raised RuntimeError: CUDA error"),
    "returns None": ("none", DET_ERR, "not a dict of scores"),
    "returns a list": ("list", DET_ERR, "not a dict of scores"),
    "returns no scores": ("empty", DET_ERR, "not a dict of scores"),
    "returns NaN": ("nan", DET_ERR, "detector returned [nan]"),
    "returns Inf": ("inf", DET_ERR, "detector returned [inf]"),
    "returns text": ("text", DET_ERR, "detector returned 'high'"),
    "returns two scores for one frame": ("two", DET_ERR, "detector returned [1.0, 1.0]"),
}


@pytest.mark.parametrize("fault", list(DETECTOR_FAULTS))
def test_detector_fault_holds_then_judges_normally(episode, fault):
    mode, kind, detail = DETECTOR_FAULTS[fault]
    episode.layer.monitor.detector.switch.arm(mode)
    assert_hold(episode.nominal(), kind, detail)
    assert_recovers(episode)


def test_hung_detector_holds_within_its_budget_and_goes_on_judging_later_frames(episode):
    switch = episode.layer.monitor.detector.switch
    switch.arm("hang")
    start = time.perf_counter()
    assert_hold(episode.nominal(), DET_SLOW, "over the 50 ms budget (0.5 control periods)")
    assert_hold(episode.nominal(), DET_SLOW, "still on an earlier frame")  # the call still runs on its thread
    assert time.perf_counter() - start < 0.5  # the layer never blocked past its budget
    switch.release()
    assert_recovers(episode)


def test_detector_history_that_raises_on_a_skipped_frame_holds():
    strided = make_fault_layer(detection_stride=2)
    episode = Episode(strided)
    assert [episode.nominal().fail_safe for _ in range(2)] == [None, None]  # frame 1 only kept in the history
    strided.monitor.detector.switch.arm("history")
    assert episode.nominal().fail_safe is None  # frame 2 is scored
    assert_hold(episode.nominal(), DET_ERR, "history buffer corrupted")  # frame 3 only kept in its history
    for _ in range(3):
        record = episode.nominal()
        assert record.fail_safe is None and record.decision == Decision.POLICY_ACTION
    strided.close()


POLICY_FAULTS = {
    "raises": ("policy", "raise", FailSafe.POLICY_ERROR, "RuntimeError: policy checkpoint and processor disagree"),
    "NaN action": ("policy", "nan", FailSafe.BAD_POLICY_ACTION, "non-finite"),
    "Inf action": ("policy", "inf", FailSafe.BAD_POLICY_ACTION, "non-finite"),
    "huge action": ("policy", "huge", FailSafe.BAD_POLICY_ACTION, "beyond 10x the envelope's per-step limits"),
    "too few components": ("policy", "short", FailSafe.BAD_POLICY_ACTION, "shape (1, 3)"),
    "no components": ("policy", "empty", FailSafe.BAD_POLICY_ACTION, "shape (1, 0)"),
    "a batch of actions": ("policy", "batch", FailSafe.BAD_POLICY_ACTION, "shape (2, 4)"),
    "a numpy action": ("policy", "numpy", FailSafe.POLICY_ERROR, "raised"),
    "an integer action": ("policy", "int", FailSafe.BAD_POLICY_ACTION, "dtype torch.int64"),
    "preprocessor raises": ("preprocessor", "raise", FailSafe.POLICY_ERROR, "KeyError"),
    "postprocessor raises": ("postprocessor", "raise", FailSafe.POLICY_ERROR, "KeyError"),
}


@pytest.mark.parametrize("concurrent", [True, False])
@pytest.mark.parametrize("fault", list(POLICY_FAULTS))
def test_policy_fault_holds_then_acts_normally(episode, fault, concurrent):
    part, mode, kind, detail = POLICY_FAULTS[fault]
    episode.layer.monitor.config.concurrent_detection = concurrent
    getattr(episode.layer, part).switch.arm(mode)
    assert_hold(episode.nominal(), kind, detail)
    assert_recovers(episode)


def test_hung_policy_holds_within_its_budget_and_is_reset_once_it_returns(episode):
    layer = episode.layer
    resets = []
    layer.policy.reset = lambda: resets.append(True)
    layer.policy.switch.arm("hang")
    start = time.perf_counter()
    assert_hold(episode.nominal(), FailSafe.POLICY_TOO_SLOW, "over the 50 ms budget (0.5 control periods)")
    record = episode.nominal()  # frames are still judged while the call runs on its thread
    assert_hold(record, FailSafe.POLICY_TOO_SLOW, "an earlier call is still running")
    assert np.isfinite(record.score)
    assert time.perf_counter() - start < 0.5 and not resets
    layer.policy.switch.release()
    assert_recovers(episode)
    assert resets  # its plan was made on a frame long gone


def test_ladder_that_raises_holds_and_the_ladder_goes_on(episode):
    ladder = episode.layer.monitor.ladder
    step = ladder.step
    ladder.step = lambda *a: (_ for _ in ()).throw(ZeroDivisionError("stage timer"))
    assert_hold(episode.nominal(), FailSafe.LADDER_ERROR, "recovery ladder raised ZeroDivisionError")
    ladder.step = step
    assert_recovers(episode)


def test_gripper_filter_that_raises_is_a_layer_error_hold(episode):
    gripper = episode.layer.monitor.gripper
    call = type(gripper).__call__
    type(gripper).__call__ = lambda self, c: (_ for _ in ()).throw(OverflowError("vote"))
    try:
        assert_hold(episode.nominal(), FailSafe.LAYER_ERROR, "OverflowError: vote")
    finally:
        type(gripper).__call__ = call
    assert_recovers(episode)


def test_decide_without_observe_holds(episode):
    monitor = episode.layer.monitor
    action = monitor.decide(torch.ones(1, 4))
    assert_hold(monitor.records[-1], FailSafe.LAYER_ERROR, "without observe()")
    assert action[0, :3].abs().sum() == 0
    assert_recovers(episode)
