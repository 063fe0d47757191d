"""The guard on the robot's I/O: every fault of a tick ends in a hold at the last measured joints (0
crashes, 0 fail-open), the nominal ticks after it drive again, the ladder moves in joint space, and after
giving up the arm holds until an operator acknowledges."""

import json

import numpy as np
import pytest
from rollout_kit import drift_policy, guarded, joints_of

from safety_layer.recovery.ladder import Stage
from safety_layer.rollout.events import SafetyEventLog
from safety_layer.step_record import Decision, FailSafe


def tick(wrapper, policy=drift_policy, corrupt_action=None):
    """One control tick as a strategy makes it; (the measured joints, what the robot was sent, the record)."""
    observation = wrapper.get_observation()
    action = policy(observation)
    if corrupt_action is not None:
        action = corrupt_action(action)
    measured = np.array([float(observation.get(k, np.nan)) for k in wrapper.guard.io.state_keys])  # as read
    sent = wrapper.send_action(action)
    return measured, sent, wrapper.guard.monitor.records[-1]


def assert_holds(measured, sent, record, kind):
    assert record.fail_safe == kind, (record.fail_safe, record.fail_safe_detail)
    assert record.decision == Decision.HOLD
    np.testing.assert_allclose(joints_of(sent), measured[:7], atol=1e-6)  # the last measured joints
    assert sent["gripper.pos"] == 0.0


def assert_drives(wrapper, ticks=2):
    for _ in range(ticks):
        measured, sent, record = tick(wrapper)
        assert record.fail_safe is None and record.decision == Decision.POLICY_ACTION, record.fail_safe_detail
        np.testing.assert_allclose(joints_of(sent), measured[:7] + 0.02, atol=1e-5)


OBSERVATION_FAULTS = {
    "camera missing": (lambda o: {k: v for k, v in o.items() if k != "wrist"}, FailSafe.BAD_OBSERVATION),
    "camera wrong shape": (lambda o: {**o, "wrist": o["wrist"][:8]}, FailSafe.BAD_OBSERVATION),
    "camera NaN float": (lambda o: {**o, "wrist": o["wrist"] * np.nan}, FailSafe.BAD_OBSERVATION),
    "joint NaN": (lambda o: {**o, "joint_2.pos": float("nan")}, FailSafe.BAD_OBSERVATION),
    "joint missing": (lambda o: {k: v for k, v in o.items() if k != "joint_4.pos"}, FailSafe.BAD_OBSERVATION),
}
DETECTOR_FAULTS = ["raise", "none", "empty", "nan", "inf", "text", "two", "list"]
ACTION_FAULTS = {
    "nan": lambda a: {**a, "joint_1.pos": float("nan")},
    "inf": lambda a: {**a, "joint_5.pos": float("inf")},
    "huge": lambda a: {**a, "joint_3.pos": 1e6},
    "missing key": lambda a: {k: v for k, v in a.items() if k != "gripper.pos"},
    "text": lambda a: {**a, "joint_2.pos": "up"},
    "far target": lambda a: {**a, "joint_6.pos": a["joint_6.pos"] + 2.0},
}


@pytest.mark.parametrize("fault", list(OBSERVATION_FAULTS))
def test_observation_fault_holds_then_drives(robot, scorer, fault):
    wrapper = guarded(robot, scorer)
    last_measured, _, _ = tick(wrapper)
    corrupt, kind = OBSERVATION_FAULTS[fault]
    robot.observation_fault = corrupt
    measured, sent, record = tick(wrapper)
    if fault.startswith("joint"):  # no usable state this tick: the last one measured holds
        measured = last_measured
    assert_holds(measured, sent, record, kind)
    assert_drives(wrapper)
    wrapper.guard.close()


@pytest.mark.parametrize("fault", DETECTOR_FAULTS)
def test_detector_fault_holds_then_drives(robot, scorer, fault):
    wrapper = guarded(robot, scorer)
    assert_drives(wrapper, 1)
    scorer.fault = fault
    assert_holds(*tick(wrapper), FailSafe.DETECTOR_ERROR)
    assert_drives(wrapper)
    wrapper.guard.close()


def test_hung_detector_holds_within_its_budget(robot, scorer):
    wrapper = guarded(robot, scorer, "--detector_budget_periods=1")
    assert_drives(wrapper, 1)
    scorer.fault = "hang"
    assert_holds(*tick(wrapper), FailSafe.DETECTOR_TOO_SLOW)
    scorer.gate.set()
    wrapper.guard.close()


@pytest.mark.parametrize("fault", list(ACTION_FAULTS))
def test_bad_strategy_action_holds_then_drives(robot, scorer, fault):
    wrapper = guarded(robot, scorer)
    assert_drives(wrapper, 1)
    kind = FailSafe.NO_POLICY_ACTION if fault in ("missing key", "text") else FailSafe.BAD_POLICY_ACTION
    assert_holds(*tick(wrapper, corrupt_action=ACTION_FAULTS[fault]), kind)
    assert_drives(wrapper)
    wrapper.guard.close()


def test_a_send_without_a_read_is_judged_on_a_fresh_observation(robot, scorer):
    wrapper = guarded(robot, scorer)
    action = drift_policy(robot.get_observation())
    wrapper.send_action(action)  # e.g. LeRobot's return-to-initial-position loop
    wrapper.send_action(action)
    records = wrapper.guard.monitor.records
    assert len(records) == 2 and all(r.decision == Decision.POLICY_ACTION for r in records)
    wrapper.guard.close()


def test_anomaly_holds_at_the_measured_joints_then_the_ladder_moves_in_joint_space(robot, scorer, tmp_path):
    resets = []
    wrapper = guarded(robot, scorer, "--recovery.er1_hold_s=0.1", "--recovery.settle_s=0.1",
                      on_policy_reset=lambda: resets.append(1))
    log = SafetyEventLog(tmp_path / "events.jsonl")
    wrapper.guard.listeners.append(log)
    assert_drives(wrapper, 1)
    scorer.level = 0.9  # every frame over the threshold: the 2-of-2 window fires on the second
    tick(wrapper)
    measured, sent, record = tick(wrapper)
    assert record.stage == Stage.ER1 and record.anomaly
    np.testing.assert_allclose(joints_of(sent), measured[:7], atol=1e-6)  # ER1: hold = measured joints
    moved = []
    for _ in range(12):
        measured, sent, record = tick(wrapper)
        if record.stage == Stage.ER2 and record.decision == Decision.RECOVERY_MOTION:
            step = joints_of(sent) - measured[:7]
            assert np.abs(step).max() <= 0.05 + 1e-6  # the layout's per-tick bound
            moved.append(np.abs(step).max())
    assert max(moved) > 0.0, "ER2 never moved the joints"
    # No ER3 (max_resets=0): it gives up and holds, whatever the policy asks, until acknowledged.
    for _ in range(40):
        measured, sent, record = tick(wrapper)
        if record.stage == Stage.GIVE_UP:
            break
    assert wrapper.guard.awaiting_ack
    scorer.level = 0.1
    for _ in range(3):
        measured, sent, record = tick(wrapper)
        assert record.awaiting_reset
        np.testing.assert_allclose(joints_of(sent), measured[:7], atol=1e-6)
    wrapper.guard.request_ack("test key")
    assert_drives(wrapper)
    assert not wrapper.guard.awaiting_ack and resets
    events = [json.loads(line)["event"] for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert events[0].startswith("gave up") and "acknowledged (test key)" in events[1]
    wrapper.guard.close()


def test_ack_outside_a_give_up_does_nothing(robot, scorer):
    wrapper = guarded(robot, scorer)
    wrapper.guard.request_ack("stray key")
    assert_drives(wrapper, 1)
    assert len(wrapper.guard.monitor.records) == 1  # no reset happened
    wrapper.guard.close()
