"""The processor-step form of the layer inside LeRobot pipelines, as lerobot-eval's rollout calls them."""

import pytest
import torch
from brightness_scorer import BrightnessScorer
from lerobot.processor import PolicyProcessorPipeline
from lerobot.utils.constants import ACTION
from reach_kit import LAYOUT, ReachEnv, lerobot_obs, make_policy, make_processors

from safety_layer.gripper import GripperFilterConfig
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.monitor import SafetyMonitor
from safety_layer.processor import GripperFilterProcessorStep, make_safety_processor_steps
from safety_layer.recovery.ladder import RecoveryConfig, Stage


def test_gripper_filter_step_filters_each_batch_row():
    pipeline = PolicyProcessorPipeline(steps=[GripperFilterProcessorStep(gripper_index=-1,
                                                                         config=GripperFilterConfig())])
    rows = []
    for g in [1.0, 1.0, 1.0, 0.0]:
        action = torch.tensor([[0.1, 0.0, g], [0.2, 0.0, 0.0]])
        rows.append(pipeline({ACTION: action})[ACTION])
    assert [r[0, -1].item() for r in rows] == [0.0, 0.0, 1.0, 1.0]
    assert all(r[1, -1].item() == 0.0 for r in rows) and rows[0][0, 0].item() == pytest.approx(0.1)
    pipeline.reset()
    assert pipeline({ACTION: torch.tensor([[0.0, 0.0, 1.0]])})[ACTION][0, -1].item() == 0.0


def test_gripper_filter_step_round_trips_through_a_saved_pipeline(tmp_path):
    step = GripperFilterProcessorStep(gripper_index=2, config=GripperFilterConfig(window=3, open_votes=2))
    PolicyProcessorPipeline(steps=[step], name="safety_post").save_pretrained(tmp_path)
    loaded = PolicyProcessorPipeline.from_pretrained(tmp_path, config_filename="safety_post.json")
    restored = loaded.steps[0]
    assert isinstance(restored, GripperFilterProcessorStep)
    assert restored.gripper_index == 2 and restored.config == GripperFilterConfig(window=3, open_votes=2)


def test_observation_and_action_steps_share_the_monitor_in_a_rollout():
    config = SafetyLayerConfig(layout=LAYOUT, recovery=RecoveryConfig(er1_hold_s=1.0, max_resets=0))
    policy = make_policy()
    monitor = SafetyMonitor(config, BrightnessScorer(threshold=0.9), on_policy_reset=policy.reset)
    obs_step, act_step = make_safety_processor_steps(monitor)
    env_pre = PolicyProcessorPipeline(steps=[obs_step])
    env_post = PolicyProcessorPipeline(steps=[act_step])
    pre, post = make_processors()

    env = ReachEnv(anomalies="occluder", occluder_start=2, occluder_steps=6)
    env_obs, _ = env.reset(seed=0)
    env_pre.reset()
    for _ in range(40):
        obs = env_pre(lerobot_obs(env_obs))
        with torch.inference_mode():
            action = post(policy.select_action(pre(obs)))
        action = env_post({ACTION: action})[ACTION]
        env_obs, _, terminated, _, _ = env.step(action[0].numpy())
        if terminated:
            break
    assert terminated
    stages = [r.stage for r in monitor.records]
    assert Stage.ER1 in stages and monitor.ladder.cleared[Stage.ER1] == 1
    held = [r for r in monitor.records if r.stage == Stage.ER1]
    assert all(r.executed_action[:3] == [0.0, 0.0, 0.0] for r in held)


def test_the_action_step_holds_a_release_pause_over_the_policys_actions():
    config = SafetyLayerConfig(layout=LAYOUT, recovery=RecoveryConfig(max_resets=0), release_pause_s=0.2)
    monitor = SafetyMonitor(config, BrightnessScorer(threshold=0.9))
    obs_step, act_step = make_safety_processor_steps(monitor)
    obs = lerobot_obs(ReachEnv().reset(seed=0)[0])
    monitor.reset()
    executed = []
    for _ in range(6):  # in this form the policy is queried every step; it says: move, and open
        obs_step.observation(dict(obs))
        executed.append(act_step.action(torch.tensor([[0.02, 0.0, 0.0, 1.0]]))[0].tolist())
    # The filter opens on step 2: that step moves with the gripper closed, step 3 holds, step 4 lets go in place.
    assert [a[3] for a in executed] == [0.0, 0.0, 0.0, 0.0, 1.0, 1.0]
    assert [a[0] for a in executed] == pytest.approx([0.02, 0.02, 0.02, 0.0, 0.0, 0.02])
