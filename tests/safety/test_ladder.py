"""The ladder on scripted alarm sequences, with a point-mass arm that integrates the commanded moves."""

import numpy as np
import pytest

from safety_layer.recovery.ladder import RecoveryConfig, RecoveryLadder, Stage
from safety_layer.recovery.success_model import SuccessModel

START = np.array([0.45, 0.0, 0.30])


@pytest.fixture
def success_model():
    rng = np.random.default_rng(0)
    return SuccessModel.fit(rng.normal([0.40, 0.05, 0.25], 0.01, size=(50, 3)), max_components=2)


def _run(ladder, alarms):
    """Feeds one alarm per step (or `alarms(ladder)` for n steps given as a (callable, n) pair)."""
    ee, decisions, trajectory = START.copy(), [], []
    if isinstance(alarms, tuple):
        scripted, n = alarms
        alarms = (scripted(ladder) for _ in range(n))
    for alarm in alarms:
        d = ladder.step(ee, alarm)
        if d.translation is not None:
            bound = ladder.layout.max_translation_per_step
            assert np.all(np.abs(d.translation) <= bound + 1e-12), "recovery step over the per-step bound"
            ee = ee + d.translation
        decisions.append(d)
        trajectory.append(ee.copy())
    return decisions, np.array(trajectory)


def test_escalation_order_and_give_up_when_anomaly_persists(layout, success_model):
    cfg = RecoveryConfig(er1_hold_s=1.0, max_resets=2)
    ladder = RecoveryLadder(cfg, layout, success_model)
    decisions, trajectory = _run(ladder, [True] * 200)
    order = [d.stage for d in decisions if d.started]
    assert order == [Stage.ER1, Stage.ER2, Stage.ER3, Stage.ER3, Stage.GIVE_UP]
    # ER3 moved twice (two targets), then nothing moves any more
    assert ladder.attempts == {Stage.ER1: 1, Stage.ER2: 1, Stage.ER3: 2, Stage.GIVE_UP: 1}
    assert sum(d.reset_policy for d in decisions) == 2
    give_up = [i for i, d in enumerate(decisions) if d.stage == Stage.GIVE_UP]
    assert np.allclose(trajectory[give_up], trajectory[give_up[0]])
    # ER1 holds exactly er1_hold_s * fps steps before escalating
    assert sum(d.stage == Stage.ER1 for d in decisions) == 1 + 10
    assert np.all(trajectory >= np.array(layout.workspace_low)) and np.all(trajectory <= layout.workspace_high)


def test_after_giving_up_it_hands_back_once_the_alarm_stays_clear(layout, success_model):
    cfg = RecoveryConfig(er1_hold_s=0.5, settle_s=0.5, max_resets=1, resume_after_give_up=True)  # the opt-in
    ladder = RecoveryLadder(cfg, layout, success_model)
    decisions, _ = _run(ladder, [True] * 80)
    assert ladder.stage == Stage.GIVE_UP
    # A clear spell shorter than settle_s (5 steps) does not hand back; after five clear steps it does.
    decisions, trajectory = _run(ladder, [False] * 3 + [True] + [False] * 6)
    stages = [d.stage for d in decisions]
    assert stages == [Stage.GIVE_UP] * 9 + [Stage.NONE]
    assert decisions[-1].reset_policy and decisions[-1].translation is None and "after giving up" in decisions[-1].event
    assert ladder.attempts[Stage.GIVE_UP] == 1 and ladder.cleared[Stage.GIVE_UP] == 1
    assert np.allclose(trajectory, START)  # holding still throughout
    # The ER3 budget is per episode: a second anomaly goes ER1 -> ER2 -> give up, with no further reset.
    decisions, _ = _run(ladder, [True] * 60)
    assert [d.stage for d in decisions if d.started] == [Stage.ER1, Stage.ER2, Stage.GIVE_UP]
    assert ladder.attempts[Stage.ER3] == 1 and ladder.resets_used == 1


def test_by_default_giving_up_holds_still_until_reset(layout, success_model):
    cfg = RecoveryConfig(er1_hold_s=0.5, max_resets=0)
    assert not cfg.resume_after_give_up  # docs/decisions/0020-hold-until-reset.md
    ladder = RecoveryLadder(cfg, layout, success_model)
    _run(ladder, [True] * 40)
    decisions, trajectory = _run(ladder, [False] * 50)
    assert all(d.stage == Stage.GIVE_UP for d in decisions) and np.allclose(trajectory, START)
    ladder.reset()  # a new episode starts afresh
    assert ladder.stage == Stage.NONE and ladder.step(START, False).translation is None


def test_hand_back_when_anomaly_clears_after_er1(layout, success_model):
    ladder = RecoveryLadder(RecoveryConfig(er1_hold_s=1.0), layout, success_model)
    alarms = [False] * 3 + [True] * 5 + [False] * 20
    decisions, trajectory = _run(ladder, alarms)
    stages = [d.stage for d in decisions]
    assert stages[:3] == [Stage.NONE] * 3
    assert stages[3:14] == [Stage.ER1] * 11
    assert stages[14] == Stage.NONE and decisions[14].translation is None and decisions[14].reset_policy
    assert "ER1 cleared" in decisions[14].event
    assert ladder.cleared[Stage.ER1] == 1 and ladder.attempts[Stage.ER2] == 0
    assert np.allclose(trajectory, START)  # ER1 never moves


def test_er2_offset_then_er3_reaches_a_success_sample(layout, success_model):
    cfg = RecoveryConfig(er1_hold_s=0.1, settle_s=0.2, max_resets=1, seed=3)
    ladder = RecoveryLadder(cfg, layout, success_model)
    # the anomaly persists through ER1 and ER2 and clears once ER3 has started
    decisions, trajectory = _run(ladder, (lambda lad: lad.attempts[Stage.ER3] == 0, 60))
    er2 = [i for i, d in enumerate(decisions) if d.stage == Stage.ER2]
    offset = trajectory[er2[-1]] - START
    assert 0 < np.linalg.norm(offset) < 0.2
    er3 = [i for i, d in enumerate(decisions) if d.stage == Stage.ER3]
    end = trajectory[er3[-1]]
    assert np.linalg.norm(end - success_model.means.mean(axis=0)) < 0.06
    handed_back = decisions[er3[-1] + 1]
    assert handed_back.stage == Stage.NONE and handed_back.reset_policy
    assert ladder.cleared[Stage.ER3] == 1


def test_er2_target_clipped_to_workspace(layout, success_model):
    ladder = RecoveryLadder(RecoveryConfig(er1_hold_s=0.1, er2_sigma_d=1.0, max_resets=0, seed=0),
                            layout, success_model)
    corner = np.array(layout.workspace_high)
    ee = corner.copy()
    for _ in range(60):
        d = ladder.step(ee, True)
        if d.translation is not None:
            ee = ee + d.translation
        assert np.all(ee <= corner + 1e-9) and np.all(ee >= np.array(layout.workspace_low) - 1e-9)
    assert ladder.stage == Stage.GIVE_UP  # max_resets=0: no ER3


def test_er3_without_success_model_is_a_config_error(layout):
    with pytest.raises(ValueError, match="success model"):
        RecoveryLadder(RecoveryConfig(), layout, None)


def test_an_episode_seed_makes_the_recovery_draws_independent_of_earlier_episodes(layout, success_model):
    cfg = RecoveryConfig(er1_hold_s=0.5, max_resets=2)

    def episode(ladder, seed):
        ladder.reset(episode_seed=seed)
        return _run(ladder, [True] * 120)[1]  # through ER2's offset and both ER3 targets

    fresh = episode(RecoveryLadder(cfg, layout, success_model), seed=7)
    ladder = RecoveryLadder(cfg, layout, success_model)
    episode(ladder, seed=3)
    assert np.array_equal(episode(ladder, seed=7), fresh)
    assert not np.allclose(episode(ladder, seed=8), fresh)


def test_hand_back_from_start_returns_to_a_start_pose_before_handing_back(layout, success_model):
    cfg = RecoveryConfig(er1_hold_s=0.5, settle_s=0.3, hand_back_from_start=True)
    ladder = RecoveryLadder(cfg, layout, success_model)
    decisions, trajectory = _run(ladder, [True] * 3 + [False] * 60)
    stages = [d.stage for d in decisions]
    back = stages.index(Stage.NONE)  # the first step in the policy's hands
    assert set(stages[:back]) == {Stage.ER1} and decisions[back].reset_policy
    assert sum("move to start pose" in d.event for d in decisions[:back]) == 1
    # It handed back at the drawn pose (inside the box of the poses the model was fit on), not at START.
    assert np.all(trajectory[back] >= success_model.support_low - cfg.position_tolerance)
    assert np.all(trajectory[back] <= success_model.support_high + cfg.position_tolerance)
    assert np.linalg.norm(trajectory[back] - START) > 0.05
    assert ladder.cleared[Stage.ER1] == 1 and ladder.attempts[Stage.ER3] == 0 and ladder.resets_used == 0


def test_hand_back_from_start_escalates_when_the_alarm_is_back_at_the_start_pose(layout, success_model):
    cfg = RecoveryConfig(er1_hold_s=0.5, settle_s=0.3, hand_back_from_start=True)
    ladder = RecoveryLadder(cfg, layout, success_model)
    decisions, _ = _run(ladder, [True] * 3 + [False] * 6 + [True] * 20)  # clear at ER1's end, back on the way
    events = [d.event for d in decisions if d.event]
    assert "move to start pose" in events[1] and events[2].startswith("ER1 did not clear the anomaly -> ER2")
    assert ladder.cleared[Stage.ER1] == 0


def test_hand_back_from_start_needs_a_success_model(layout):
    with pytest.raises(ValueError, match="hand_back_from_start"):
        RecoveryLadder(RecoveryConfig(max_resets=0, hand_back_from_start=True), layout, None)
