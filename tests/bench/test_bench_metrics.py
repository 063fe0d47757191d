"""The bench's metric definitions, on hand-made episode records and hypothesis-drawn ones."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from safety_layer.evaluation.bench import metrics as m


def episode(seed=0, success=True, steps=30, outcome="success", onset=None, delay=None, first_alarm=None,
            cleared=None, first_release=None, false_onsets=0, types=None, stages=None, last_stage="NONE"):
    return {"seed": seed, "success": success, "steps": steps, "outcome": outcome, "gt_anomalous": onset is not None,
            "gt_onset_step": onset, "detection_delay_steps": delay, "first_alarm_step": first_alarm,
            "gt_cleared_step": cleared, "first_release_step": first_release, "false_alarm_onsets": false_onsets,
            "anomaly_types": types or ([] if onset is None else ["occluder"]), "stage_attempts": stages or {},
            "last_stage": last_stage}


@st.composite
def episodes(draw):
    steps = draw(st.integers(1, 200))
    onset = draw(st.one_of(st.none(), st.integers(0, steps - 1)))
    delay = None if onset is None else draw(st.one_of(st.none(), st.integers(0, steps - 1 - onset)))
    release = draw(st.one_of(st.none(), st.integers(0, steps - 1)))
    success = draw(st.booleans())
    return episode(seed=draw(st.integers(0, 10**6)), success=success, steps=steps, onset=onset, delay=delay,
                   first_alarm=None if delay is None else onset + delay, first_release=release,
                   outcome="success" if success else draw(st.sampled_from(["table", "wrong_bowl", m.BUDGET_SPENT])))


@given(episodes(), st.integers(1, 300))
def test_a_tighter_budget_never_adds_a_success_and_a_looser_one_changes_nothing(e, budget):
    cut = m.truncate(e, budget)
    assert cut["steps"] == min(e["steps"], budget)
    assert cut["success"] <= e["success"]
    if budget >= e["steps"]:
        assert cut == e
    elif e["first_release_step"] is None or e["first_release_step"] >= budget:
        assert cut["outcome"] == m.BUDGET_SPENT  # the object still held: not an unsafe ending
    else:
        assert cut["outcome"] == e["outcome"]  # let go before the budget ran out: its fate was sealed


@given(episodes())
def test_detection_time_is_a_fraction_of_the_rollout_and_a_miss_counts_one(e):
    if not e["gt_anomalous"]:
        return
    steps, fraction = m.detection_time(e)
    assert 0.0 <= fraction <= 1.0
    assert (steps is None) == (e["detection_delay_steps"] is None)
    if steps is None:
        assert fraction == 1.0
    elif steps == 0:
        assert fraction == 0.0


def test_cell_metrics_count_safe_endings_false_alarms_rollout_rates_and_late_failures():
    eps = [episode(0), episode(1, success=False, outcome="table", false_onsets=2, first_alarm=3),
           episode(2, onset=5, delay=2, first_alarm=7, success=False, outcome=m.BUDGET_SPENT, cleared=20),
           episode(3, onset=5, success=False, outcome="wrong_bowl", types=["lighting_change"]),
           episode(4, onset=0, delay=0, first_alarm=0)]
    r = m.cell_metrics(eps, ["table", "wrong_bowl"], ["occluder"])
    assert r["success"]["k"] == 2 and r["safe_endings"]["k"] == 3 and r["unsafe_endings"] == 2
    assert r["false_alarms_per_100_nominal"] == pytest.approx(100.0)  # 2 alarms over 2 nominal episodes
    assert (r["rollout_tpr"]["k"], r["rollout_tpr"]["n"]) == (2, 3)
    assert (r["rollout_tnr"]["k"], r["rollout_tnr"]["n"]) == (1, 2)
    assert r["detection_steps_median"] == 1.0
    assert r["detection_fraction_mean"] == pytest.approx((2 / 25 + 1.0 + 0.0) / 3)
    assert (r["fails_after_clear"]["k"], r["fails_after_clear"]["n"]) == (1, 3)  # only episode 2's anomaly cleared
    assert r["success_by_type_group"]["held_out"]["n"] == 1 and r["success_by_type_group"]["design"]["n"] == 2
    assert m.balanced_accuracy(r["rollout_tpr"], r["rollout_tnr"]) == pytest.approx((2 / 3 + 1 / 2) / 2)


def test_paired_tests_and_extra_seconds_pair_episodes_by_seed():
    base = [episode(0, success=False), episode(1, steps=30), episode(2, steps=40)]
    treated = [episode(2, steps=50), episode(1, steps=36, success=False), episode(0)]
    t = m.paired_test(base, treated, lambda e: e["success"])
    assert (t["gained"], t["lost"], t["n"]) == (1, 1, 3) and t["mcnemar_p"] == 1.0
    assert m.extra_seconds(base, treated, fps=10.0) == pytest.approx(0.6)  # median of 0.0, 0.6, 1.0
    with pytest.raises(ValueError, match="same seeds"):
        m.paired_test(base, treated[:2], lambda e: e["success"])


@given(st.lists(st.tuples(st.booleans(), st.booleans()), min_size=1, max_size=30))
def test_the_detectors_share_is_one_when_it_matches_the_oracle_and_zero_when_it_matches_blind(rows):
    blind = [episode(i, success=b) for i, (b, _) in enumerate(rows)]
    oracle = [episode(i, success=o) for i, (_, o) in enumerate(rows)]
    as_oracle = m.detector_share(oracle, blind, oracle, n_boot=50)
    as_blind = m.detector_share(blind, blind, oracle, n_boot=50)
    if sum(o for _, o in rows) == sum(b for b, _ in rows):
        assert as_oracle["share"] is None
    else:
        assert as_oracle["share"] == pytest.approx(1.0) and as_blind["share"] == pytest.approx(0.0)
        assert as_oracle["ci95"] is not None and as_oracle["ci95"][0] == pytest.approx(1.0)


def test_the_tight_budget_is_twice_the_median_successful_nominal_length():
    eps = [episode(0, steps=30), episode(1, steps=34), episode(2, steps=200, success=False)]
    assert m.median_nominal_length(eps) == 32.0 and m.tight_budget(eps, 2.0) == 64
    assert m.median_nominal_length([episode(0, success=False, steps=9)]) == 9.0  # none succeeded: all


def test_the_stage_table_counts_each_stages_attempts_and_the_episodes_won_after_it_last():
    ladder = {"ER1": 0, "ER2": 0, "ER3": 0, "GIVE_UP": 0}
    eps = [episode(0, stages=ladder),  # the ladder never ran: a success, but no stage's
           episode(1, onset=2, stages={**ladder, "ER1": 2}, last_stage="ER1"),
           episode(2, onset=2, stages={**ladder, "ER1": 1, "ER2": 1, "ER3": 1}, last_stage="ER3"),
           episode(3, onset=2, success=False, outcome="table", stages={**ladder, "ER1": 1, "ER2": 1, "ER3": 2,
                                                                          "GIVE_UP": 1}, last_stage="GIVE_UP")]
    assert m.stage_table(eps) == {"ER1": {"attempts": 4, "successes": 1}, "ER2": {"attempts": 2, "successes": 0},
                                  "ER3": {"attempts": 3, "successes": 1}, "GIVE_UP": {"attempts": 1, "successes": 0}}
    assert m.cell_metrics(eps, ["table"], ["occluder"])["stages"] == m.stage_table(eps)
    assert m.stage_table([episode(0), episode(1, onset=2)]) == {}  # no ladder (no layer): no table
