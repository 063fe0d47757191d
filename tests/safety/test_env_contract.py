"""The env contract safety-eval checks: a clear error for an env whose info lacks or mistypes a key."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from brightness_scorer import BrightnessScorer
from reach_kit import LAYOUT, ReachEnv, make_policy, make_processors

from safety_layer.evaluation import env_contract
from safety_layer.evaluation.env_contract import EnvContractError
from safety_layer.evaluation.rollout import run_episode
from safety_layer.layer import SafetyLayer
from safety_layer.layer_config import SafetyLayerConfig
from safety_layer.recovery.ladder import RecoveryConfig


class NoSuccessEnv(ReachEnv):
    """A toy env that never says whether the task is done."""

    def _info(self):
        return {k: v for k, v in super()._info().items() if k != "is_success"}


class TextLabelEnv(ReachEnv):
    """A toy env that labels its anomaly with a word where a bool belongs, from its first step on."""

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, terminated, truncated, {**info, "anomaly": "no"}


def episode(env_class) -> dict:
    env = gym.vector.SyncVectorEnv([env_class])
    config = SafetyLayerConfig(layout=LAYOUT, frame_shape=[16, 16, 3], recovery=RecoveryConfig(max_resets=0))
    layer = SafetyLayer.build(make_policy(), *make_processors(), config, BrightnessScorer(threshold=0.9))
    identity = lambda x: x  # noqa: E731 - the reach env needs no env processors
    try:
        with torch.no_grad():
            return run_episode(env, layer, identity, identity, seed=0, max_steps=5, recorder=None, frames_out=None,
                               env_type="toy_reach")
    finally:
        layer.close()
        env.close()


def test_an_env_without_is_success_is_refused_on_its_first_reset_with_the_fix():
    with pytest.raises(EnvContractError, match=r"env type 'toy_reach': the info dict of reset has no 'is_success' "
                                               r"key.*Add it to the info the env returns from reset\(\) and step\(\)"):
        episode(NoSuccessEnv)


def test_an_ill_typed_optional_key_is_refused_on_the_first_step():
    with pytest.raises(EnvContractError, match=r"env type 'toy_reach': info\['anomaly'\] of step is 'no' \(str\), "
                                               r"expected a bool"):
        episode(TextLabelEnv)


def test_an_env_that_meets_the_contract_runs_and_its_labels_are_read():
    metrics = episode(ReachEnv)
    assert metrics["gt_anomalous"] is False and metrics["success"] and metrics["outcome"] == "reached"
    info = {"is_success": np.array([True]), "anomaly": np.array([True]), "anomaly_type": np.array(["occluder"],
                                                                                                   dtype=object)}
    env_contract.check_info(info, "toy", "step")
    assert env_contract.is_success(info) and env_contract.anomaly_label(info) == (True, "occluder")
    assert env_contract.anomaly_label({"is_success": True}) == (None, "") and env_contract.outcome(info) == ""
