"""After giving up the layer holds until it is reset, by default (docs/decisions/0020-hold-until-reset.md);
resuming on its own once the alarm clears is an explicit opt-in."""

import pytest
from brightness_scorer import BrightnessScorer
from reach_kit import LAYOUT, ReachEnv, lerobot_obs, make_policy, make_processors

from safety_layer.evaluation.metrics import episode_metrics
from safety_layer.layer import SafetyLayer
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.recovery.ladder import RecoveryConfig, Stage
from safety_layer.step_record import Decision


def run(resume: bool, steps: int = 30):
    pre, post = make_processors()
    recovery = RecoveryConfig(er1_hold_s=0.3, er2_sigma_d=0.0, settle_s=0.2, move_timeout_s=0.2, max_resets=0,
                              resume_after_give_up=resume)
    layer = SafetyLayer.build(make_policy(), pre, post, SafetyLayerConfig(layout=LAYOUT, frame_shape=[16, 16, 3],
                                                                          recovery=recovery), BrightnessScorer(threshold=0.9))
    env = ReachEnv(anomalies="occluder", occluder_start=1, occluder_steps=10)  # outlasts ER1 and ER2
    env_obs, _ = env.reset(seed=0)
    layer.reset()
    for _ in range(steps):
        env_obs, *_ = env.step(layer.select_action(lerobot_obs(env_obs))[0].numpy())
    return layer, env, env_obs


@pytest.mark.parametrize("resume", [False, True])
def test_after_giving_up_the_layer_holds_until_reset_unless_resume_is_opted_in(resume):
    layer, env, env_obs = run(resume)
    records = layer.records
    gave_up = next(r.step for r in records if r.stage == Stage.GIVE_UP)
    after = records[gave_up:]
    if resume:  # the occluder is gone: the policy drives again on its own
        assert after[-1].stage == Stage.NONE and after[-1].decision == Decision.POLICY_ACTION
        assert not any(r.awaiting_reset for r in records)
        return
    # The occluder went at step 11, yet the arm stays held, every step saying it waits for a reset.
    assert all(r.stage == Stage.GIVE_UP and r.awaiting_reset and r.executed_action[:3] == [0.0] * 3 for r in after)
    n = len(records)
    metrics = episode_metrics(records, [False] * n, set(), [0.0] * n, False, 0, None, {}, [False] * n)
    assert metrics["awaiting_reset_steps"] == len(after)
    layer.reset()  # the operator's acknowledgement
    layer.select_action(lerobot_obs(env_obs))
    assert layer.records[-1].decision == Decision.POLICY_ACTION and not layer.records[-1].awaiting_reset
