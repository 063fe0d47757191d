"""End to end on the bowl scene: a covered wrist camera triggers ER1 and the episode still succeeds.

The policy is the env's scripted expert behind a real PreTrainedPolicy (it reads privileged sim
state, which is fine for a test: the layer under test sees only observations and actions). The
success model is fitted on the expert's own nominal start poses; the detector is the brightness
scorer, which a cloth over the lens drives far above its nominal range.
"""

from dataclasses import dataclass

import numpy as np
import pytest
import torch
from brightness_scorer import BrightnessScorer
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.configs.policies import PreTrainedConfig
from lerobot.envs.factory import make_env, make_env_pre_post_processors
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_STATE
from reach_kit import InferenceOnlyConfig, make_processors

from safety_layer.evaluation.preset import resolve_preset
from safety_layer.evaluation.rollout import run_episode
from safety_layer.layer import SafetyLayer
from safety_layer.recovery.ladder import Stage
from safety_layer.recovery.success_model import SuccessModel
from safety_layer.rerun_log import EpisodeRecorder

bowl = pytest.importorskip("lerobot_env_bowl")
from lerobot_env_bowl.expert import ScriptedExpert  # noqa: E402


@PreTrainedConfig.register_subclass("_safety_bowl_expert")
@dataclass
class BowlExpertConfig(InferenceOnlyConfig):
    pass


class BowlExpertPolicy(PreTrainedPolicy):
    config_class = BowlExpertConfig
    name = "_safety_bowl_expert"

    def __init__(self, config, expert: ScriptedExpert, **kwargs):
        super().__init__(config)
        self.expert = expert

    def get_optim_params(self):
        return []

    def reset(self):
        self.expert.reset()

    def forward(self, batch):
        raise TypeError("the scripted expert has no trainable parameters: it is only run, never trained")

    def predict_action_chunk(self, batch, **kwargs):
        return self.select_action(batch)[:, None]

    def select_action(self, batch, **kwargs):
        return torch.from_numpy(self.expert.act())[None]


def _env(anomalies):
    cfg = bowl.BowlEnvConfig(anomalies=anomalies)
    envs = make_env(cfg, n_envs=1, use_async_envs=False)
    return cfg, envs, next(iter(next(iter(envs.values())).values()))


def _nominal_start_poses(n=12):
    _, envs, env = _env(None)
    starts, outcomes = [], []
    for seed in range(100, 100 + n):
        obs, _ = env.reset(seed=[seed])
        starts.append(obs["agent_pos"][0, :3].copy())
        expert = ScriptedExpert(env.envs[0].unwrapped, seed=seed)
        success = False
        for _ in range(200):
            obs, _, term, trunc, info = env.step(expert.act()[None])
            if term[0] or trunc[0]:
                success = bool(info["final_info"]["is_success"][0])
                break
        outcomes.append(success)
    env.close()
    return np.array(starts), np.array(outcomes)


def test_covered_camera_triggers_er1_and_episode_succeeds(tmp_path):
    starts, outcomes = _nominal_start_poses()
    assert outcomes.mean() > 0.5
    success_model = SuccessModel.fit(starts[outcomes], max_components=3)

    env_cfg, envs, env = _env("camera_covered")
    expert = ScriptedExpert(env.envs[0].unwrapped, seed=0)
    policy = BowlExpertPolicy(BowlExpertConfig(
        device="cpu", push_to_hub=False,
        input_features={OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(14,))},
        output_features={ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(7,))}), expert)
    pre, post = make_processors()
    layer_cfg = resolve_preset("bowl")
    layer_cfg.max_episode_steps = 200
    # The cover outlasts the ladder: this episode succeeds by the opt-in hand-back after giving up
    # (the default holds until reset; docs/decisions/0020-hold-until-reset.md).
    layer_cfg.recovery.resume_after_give_up = True
    layer = SafetyLayer.build(policy, pre, post, layer_cfg, BrightnessScorer(threshold=0.7), success_model)
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy.config)

    recorder = EpisodeRecorder(tmp_path / "bowl.rrd", ["observation.images.wrist", "observation.images.scene"],
                               ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"])
    metrics = run_episode(env, layer, env_pre, env_post, seed=0, max_steps=200, recorder=recorder, frames_out=None,
                          env_type="bowl")
    recorder.close()
    env.close()

    assert metrics["gt_anomalous"] and metrics["gt_onset_step"] == 0
    assert metrics["stages_run"][0] == "ER1" and metrics["detection_delay_steps"] == 1
    assert metrics["success"], f"episode failed after {metrics['stages_run']}"
    assert layer.monitor.ladder.attempts[Stage.ER1] >= 1
    assert metrics["steps"] <= 200 and (tmp_path / "bowl.rrd").stat().st_size > 0
