"""ppo-train on the toy reach env: the return improves, the checkpoints load through LeRobot's factory."""

import json

import draccus
import pytest
from lerobot.configs import PreTrainedConfig
from lerobot.policies.factory import make_policy
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot_policy_ppo.evaluation import evaluate
from lerobot_policy_ppo.train import EvalSchedule, PPOHyperparameters, TrainPPOConfig, train
from ppo_toy_env import ToyReachEnvConfig


def toy_config(tmp_path, total_timesteps: int, every_steps: int, n_episodes: int) -> TrainPPOConfig:
    cfg = TrainPPOConfig(
        env=ToyReachEnvConfig(), n_envs=2, vec_env="dummy", progress_bar=False, output_dir=tmp_path / "run",
        ppo=PPOHyperparameters(total_timesteps=total_timesteps, n_steps=256, batch_size=128, n_epochs=5,
                               learning_rate=1e-3),
        eval=EvalSchedule(every_steps=every_steps, n_episodes=n_episodes, seed=500))
    cfg.policy.pi_layers, cfg.policy.vf_layers = [32, 32], [32, 32]
    return cfg


def load_checkpoint(directory):
    register_third_party_plugins()
    policy_cfg = PreTrainedConfig.from_pretrained(directory)
    policy_cfg.pretrained_path = directory
    return make_policy(policy_cfg, env_cfg=ToyReachEnvConfig())  # as safety-eval and lerobot-eval load it


def test_training_writes_checkpoints_that_replay_their_evaluation(tmp_path):
    cfg = toy_config(tmp_path, total_timesteps=512, every_steps=512, n_episodes=5)
    history = train(cfg).history
    assert [entry["timesteps"] for entry in history] == [0, 512]
    info = json.loads((cfg.output_dir / "train_info.json").read_text())
    assert info["evaluations"] == history
    checkpoints = cfg.output_dir / "checkpoints"
    # `last` is the policy after the final evaluation: it plays those episodes again, return for return.
    replay = evaluate(load_checkpoint(checkpoints / "last" / "pretrained_model"), ToyReachEnvConfig(), 5, 500)
    assert replay.successes == history[-1]["successes"]
    assert replay.mean_return == pytest.approx(history[-1]["mean_return"], abs=1e-4)
    best = evaluate(load_checkpoint(checkpoints / "best" / "pretrained_model"), ToyReachEnvConfig(), 5, 500)
    assert (best.success_rate, best.mean_return) == pytest.approx(
        (info["best"]["success_rate"], info["best"]["mean_return"]), abs=1e-4)


@pytest.mark.slow
def test_training_improves_return_on_the_toy_env(tmp_path):
    history = train(toy_config(tmp_path, total_timesteps=6144, every_steps=3072, n_episodes=20)).history
    untrained, final = history[0], history[-1]
    assert untrained["timesteps"] == 0 and final["timesteps"] >= 6144
    assert final["mean_return"] > untrained["mean_return"] + 3.0
    assert final["success_rate"] > untrained["success_rate"] + 0.3


def test_cli_arguments_parse_into_the_train_config():
    register_third_party_plugins()
    cfg = draccus.parse(TrainPPOConfig, args=["--env.type=ppo_toy_reach", "--policy.pi_layers=[8]",
                                              "--ppo.n_steps=64", "--ppo.batch_size=32", "--n_envs=2"])
    assert isinstance(cfg.env, ToyReachEnvConfig) and cfg.policy.pi_layers == [8] and cfg.ppo.n_steps == 64


def test_config_rejects_a_batch_that_does_not_divide_the_rollout():
    with pytest.raises(ValueError, match="batch_size"):
        TrainPPOConfig(env=ToyReachEnvConfig(), n_envs=3, ppo=PPOHyperparameters(n_steps=100, batch_size=64))


def test_training_names_an_observation_key_the_env_lacks(tmp_path):
    cfg = toy_config(tmp_path, total_timesteps=512, every_steps=512, n_episodes=5)
    cfg.policy.observation_keys = ["observation.state", "observation.velocity"]
    with pytest.raises(ValueError, match="observation.velocity"):
        train(cfg)


def test_wall_clock_budget_stops_training_with_a_final_checkpoint(tmp_path):
    cfg = toy_config(tmp_path, total_timesteps=1_000_000, every_steps=1_000_000, n_episodes=2)
    cfg.max_train_s = 0.5
    history = train(cfg).history
    assert 0 < history[-1]["timesteps"] < 1_000_000
    assert (cfg.output_dir / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()


def test_training_stops_at_the_first_evaluation_that_reaches_the_success_target(tmp_path):
    cfg = toy_config(tmp_path, total_timesteps=1_000_000, every_steps=512, n_episodes=10)
    cfg.eval.stop_at_success_rate = 0.3
    history = train(cfg).history
    reached = [entry["timesteps"] for entry in history[1:] if entry["success_rate"] >= 0.3]
    assert reached and reached[0] == history[-1]["timesteps"] < 1_000_000  # the first one that reached it
    info = json.loads((cfg.output_dir / "train_info.json").read_text())
    assert info["best"]["success_rate"] >= 0.3


def test_config_rejects_a_success_target_outside_zero_to_one():
    with pytest.raises(ValueError, match="stop_at_success_rate"):
        TrainPPOConfig(env=ToyReachEnvConfig(), eval=EvalSchedule(stop_at_success_rate=1.5))
