"""One evaluation episode: the env, the env processors and the safety layer, step by step."""

import numpy as np
import torch
from lerobot.envs.utils import preprocess_observation
from lerobot.utils.constants import ACTION

from safety_layer.evaluation import env_contract
from safety_layer.evaluation.episode_feed import EpisodeFeed
from safety_layer.evaluation.metrics import episode_metrics
from safety_layer.layer import SafetyLayer
from safety_layer.rerun_log import EpisodeRecorder
from safety_layer.step_record import FailSafe


def lerobot_frames(observation: dict) -> dict[str, np.ndarray]:
    """Camera tensors (1, 3, H, W) in [0, 1] back to uint8 HWC for logging."""
    return {k: (v[0].permute(1, 2, 0).clamp(0, 1) * 255).round().to(torch.uint8).cpu().numpy()
            for k, v in observation.items()
            if k.startswith("observation.image") and isinstance(v, torch.Tensor) and v.ndim == 4}


def run_episode(env, layer: SafetyLayer, env_preprocessor, env_postprocessor, seed: int, max_steps: int,
                recorder: EpisodeRecorder | None, frames_out: list | None, env_type: str,
                feed: EpisodeFeed | None = None) -> dict:
    """One episode in a 1-env vector env whose info meets `env_contract`; returns its per-episode metrics.
    `feed` gets each frame's ground-truth label before the layer judges it (a benchmark's oracle)."""
    ladder = layer.monitor.ladder
    attempts0 = dict(ladder.attempts) if ladder else {}
    layer.reset(episode_seed=seed)
    observation, info = env.reset(seed=[seed])
    env_contract.check_info(info, env_type, "reset")
    labels, types, rewards, success = [], set(), [], False
    for step in range(max_steps):
        gt, gt_type = env_contract.anomaly_label(info)
        labels.append(bool(gt))
        if gt_type:
            types.add(gt_type)
        if feed is not None:
            feed.frame_label(gt)
        obs = preprocess_observation(observation)
        obs["task"] = env_contract.task_description(env)
        obs = env_preprocessor(obs)
        action = layer.select_action(obs)
        if recorder is not None:
            try:
                recorder.log_step(layer.records[-1], lerobot_frames(obs), gt, gt_type)
            except Exception as error:  # the step's record is incomplete: do not act on it
                action = layer.monitor.hold_instead(
                    FailSafe.LOGGING_ERROR, f"the Rerun recording raised {type(error).__name__}: {error}")
        action = env_postprocessor({ACTION: action})[ACTION]
        if frames_out is not None:
            frames_out.append(env.call("render")[0])
        observation, reward, terminated, truncated, info = env.step(action.cpu().numpy())
        if step == 0:
            env_contract.check_info(info, env_type, "step")
        rewards.append(float(reward[0]))
        success = success or env_contract.is_success(info)
        if terminated[0] or truncated[0] or success:
            break
    # Why the episode ended, if the env says.
    outcome = env_contract.outcome(info)
    if not outcome and len(layer.records) >= max_steps:
        outcome = "step budget spent"
    gripper = layer.monitor.config.gripper
    released = [abs(r.gripper_filtered - gripper.open_value) < abs(r.gripper_filtered - gripper.closed_value)
                for r in layer.records]
    return episode_metrics(layer.records, labels, types, rewards, success, seed, ladder, attempts0, released,
                           outcome)
