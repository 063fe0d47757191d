"""The oracle and blind scorers, alone and driving a real SafetyMonitor."""

import numpy as np
import pytest
import torch
from reach_kit import LAYOUT

from safety_layer.evaluation.bench.scorers import AlarmProcess, BlindScorer, OracleScorer
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.monitor import SafetyMonitor
from safety_layer.recovery.ladder import RecoveryConfig
from safety_layer.step_record import FailSafe


def blind_alarms(seed: int, onset: float, stay: float, n: int = 400) -> list[bool]:
    scorer = BlindScorer()
    scorer.begin_episode(seed, {"onset": onset, "stay": stay})
    return [scorer.score_views({})["blind"][0] >= scorer.threshold for _ in range(n)]


def test_blind_alarms_repeat_per_seed_and_follow_the_matched_process():
    assert blind_alarms(7, 0.1, 0.8) == blind_alarms(7, 0.1, 0.8)
    assert blind_alarms(7, 0.1, 0.8) != blind_alarms(8, 0.1, 0.8)
    assert not any(blind_alarms(1, 0.0, 0.9)) and all(blind_alarms(1, 1.0, 1.0))
    # The chain's stationary alarm share: onset / (onset + 1 - stay) = 0.1 / 0.3.
    alarms = blind_alarms(3, 0.1, 0.8, n=20000)
    assert np.mean(alarms) == pytest.approx(1 / 3, abs=0.03)
    process = AlarmProcess.of_episode({"alarm_transitions": {"miss_miss": 9, "miss_hit": 1, "hit_hit": 3, "hit_miss": 1}})
    assert process == AlarmProcess(onset=0.1, stay=0.75)


def state_obs(x: float) -> dict:
    return {"observation.state": torch.tensor([[x, 0.0, 0.3, 0.0]])}


def test_the_oracle_alarms_on_the_label_of_the_frame_it_judges_and_holds_without_one():
    oracle = OracleScorer()
    monitor = SafetyMonitor(SafetyLayerConfig(layout=LAYOUT, recovery=RecoveryConfig(max_resets=0)), oracle)
    monitor.reset(episode_seed=0)
    oracle.begin_episode(0, {})
    decisions = []
    for label in (False, False, True, True, False):
        oracle.frame_label(label)
        monitor.observe(state_obs(0.5))
        monitor.decide(torch.zeros(1, 4))
        decisions.append(monitor.records[-1].anomaly)
    assert decisions == [False, False, True, True, False]
    oracle.frame_label(None)  # an env without labels: the oracle cannot judge, so the arm holds
    monitor.observe(state_obs(0.5))
    monitor.decide(torch.zeros(1, 4))
    assert monitor.records[-1].fail_safe == FailSafe.DETECTOR_ERROR
