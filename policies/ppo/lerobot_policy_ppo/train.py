"""ppo-train: stable-baselines3 PPO on a LeRobot env's state, written as a LeRobot-loadable checkpoint.

    uv run --frozen python -m lerobot_policy_ppo.train \
        --config_path=safety_layer/configs/policy/ppo-door.yaml --output_dir=outputs/ppo_door

Writes ``OUTPUT_DIR/checkpoints/{best,last}/pretrained_model`` (config.json, model.safetensors and the
processor JSONs: ``--policy.path=`` of lerobot-eval and safety-eval) and ``OUTPUT_DIR/train_info.json``
(every periodic evaluation, the wall time). Why SB3 and how its network becomes a ``PreTrainedPolicy``:
docs/decisions/0023-ppo-policy.md.
"""

import json
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path

import draccus
import torch
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import env_to_policy_features
from lerobot.utils.constants import ACTION
from lerobot.utils.import_utils import register_third_party_plugins
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

from .configuration_ppo import PPOConfig
from .evaluation import EvalResult, evaluate
from .modeling_ppo import PPOPolicy, actor_critic_kwargs
from .processor_ppo import make_ppo_pre_post_processors
from .state_env import make_raw_env, make_training_env, observation_dim

VEC_ENVS = ("subproc", "dummy")


@dataclass
class PPOHyperparameters:
    """SB3 PPO's arguments (its names and defaults, but for the rollout length per env)."""

    total_timesteps: int = 500_000
    learning_rate: float = 3e-4
    n_steps: int = 512
    batch_size: int = 256
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = None


@dataclass
class EvalSchedule:
    """Every ``every_steps`` env steps (all envs together), ``n_episodes`` seeded from ``seed``."""

    every_steps: int = 50_000
    n_episodes: int = 20
    seed: int = 1_000_000
    # Training stops once an evaluation reaches this success rate (SB3's StopTrainingOnRewardThreshold, on
    # success instead of return); None trains to total_timesteps or max_train_s.
    stop_at_success_rate: float | None = None


@dataclass
class TrainPPOConfig:
    env: EnvConfig | None = None
    policy: PPOConfig = field(default_factory=PPOConfig)
    ppo: PPOHyperparameters = field(default_factory=PPOHyperparameters)
    eval: EvalSchedule = field(default_factory=EvalSchedule)
    # Parallel envs: "subproc" steps each in its own process (SB3's SubprocVecEnv), "dummy" in this one.
    n_envs: int = 4
    vec_env: str = "subproc"
    # VecNormalize's return scaling during training (observation statistics: policy.normalize_observations).
    normalize_reward: bool = True
    seed: int = 0
    output_dir: Path = Path("outputs/ppo")
    progress_bar: bool = True
    torch_threads: int = 1
    # Wall-clock budget (s): training stops at the first env step past it, evaluated and saved as at the end.
    max_train_s: float | None = None

    def __post_init__(self):
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"--vec_env={self.vec_env!r}: use one of {VEC_ENVS}")
        if self.n_envs < 1:
            raise ValueError(f"--n_envs={self.n_envs}: must be >= 1")
        target = self.eval.stop_at_success_rate
        if target is not None and not 0.0 < target <= 1.0:
            raise ValueError(f"--eval.stop_at_success_rate={target}: a success rate in (0, 1], or null to train on")
        if (self.ppo.n_steps * self.n_envs) % self.ppo.batch_size:
            raise ValueError(f"--ppo.batch_size={self.ppo.batch_size} must divide n_steps x n_envs = "
                             f"{self.ppo.n_steps * self.n_envs} (one rollout), so no minibatch is truncated")


def configure_policy(cfg: TrainPPOConfig) -> PPOConfig:
    """The policy config with the env's features and action bounds filled in (and checked)."""
    features = env_to_policy_features(cfg.env)
    observation_dim(cfg.env, cfg.policy.observation_keys)  # names a key the env lacks
    policy_cfg = cfg.policy
    policy_cfg.input_features = {key: features[key] for key in policy_cfg.observation_keys}
    policy_cfg.output_features = {ACTION: features[ACTION]}
    env = make_raw_env(cfg.env)
    try:
        policy_cfg.action_low = env.action_space.low.astype(float).tolist()
        policy_cfg.action_high = env.action_space.high.astype(float).tolist()
    finally:
        env.close()
    policy_cfg.device = "cpu"
    policy_cfg.validate_features()
    return policy_cfg


def save_checkpoint(policy: PPOPolicy, directory: Path) -> None:
    """config.json + model.safetensors + the processors, as lerobot-train lays out ``pretrained_model``."""
    policy.save_pretrained(directory)
    preprocessor, postprocessor = make_ppo_pre_post_processors(policy.config)
    preprocessor.save_pretrained(directory)
    postprocessor.save_pretrained(directory)


class PeriodicEvaluation(BaseCallback):
    """Copies SB3's net into the LeRobot policy, evaluates it, saves ``last`` and (if better) ``best``."""

    def __init__(self, policy: PPOPolicy, cfg: TrainPPOConfig, vec_normalize: VecNormalize):
        super().__init__()
        self.policy, self.cfg, self.vec_normalize = policy, cfg, vec_normalize
        self.next_eval = cfg.eval.every_steps
        self.history: list[dict] = []
        self.best: tuple[float, float] | None = None
        self.start = time.monotonic()

    def _on_training_start(self) -> None:
        self.evaluate_and_save()  # the untrained policy: the baseline every later evaluation is read against

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_eval:
            self.next_eval += self.cfg.eval.every_steps
            target = self.cfg.eval.stop_at_success_rate
            if self.evaluate_and_save().success_rate >= (math.inf if target is None else target):
                logging.info("success rate %.2f reached: training stops", target)
                return False
        budget = self.cfg.max_train_s
        return budget is None or time.monotonic() - self.start < budget  # False stops SB3's learn()

    def _on_training_end(self) -> None:
        if not self.history or self.history[-1]["timesteps"] != self.num_timesteps:
            self.evaluate_and_save()

    def evaluate_and_save(self) -> EvalResult:
        self.policy.load_from_sb3(self.model.policy, self.vec_normalize.obs_rms if self.vec_normalize.norm_obs else None)
        self.policy.eval()
        result = evaluate(self.policy, self.cfg.env, self.cfg.eval.n_episodes, self.cfg.eval.seed)
        checkpoints = self.cfg.output_dir / "checkpoints"
        save_checkpoint(self.policy, checkpoints / "last" / "pretrained_model")
        score = (result.success_rate, result.mean_return)
        if self.best is None or score > self.best:
            self.best = score
            save_checkpoint(self.policy, checkpoints / "best" / "pretrained_model")
        self.history.append({"timesteps": self.num_timesteps, "wall_s": round(time.monotonic() - self.start, 1),
                             **result.to_dict()})
        logging.info("eval at %d steps: success %d/%d, return %.2f, length %.1f", self.num_timesteps,
                     result.successes, result.n_episodes, result.mean_return, result.mean_length)
        self.write_info()
        return result

    def write_info(self) -> None:
        info = {"wall_s": round(time.monotonic() - self.start, 1), "timesteps": self.num_timesteps,
                "best": {"success_rate": self.best[0], "mean_return": self.best[1]} if self.best else None,
                "evaluations": self.history}
        (self.cfg.output_dir / "train_info.json").write_text(json.dumps(info, indent=2))


def make_vec_env(cfg: TrainPPOConfig) -> VecNormalize:
    factories = [partial(make_training_env, cfg.env, cfg.policy) for _ in range(cfg.n_envs)]
    # "fork": a worker inherits this process's imports (a forkserver or spawned worker re-imports LeRobot's
    # policy registry, minutes on a loaded 2-core machine); each builds its env only after the fork, and
    # the state-only env opens no GL context.
    vec_env = (SubprocVecEnv(factories, start_method="fork") if cfg.vec_env == "subproc" and cfg.n_envs > 1
               else DummyVecEnv(factories))
    return VecNormalize(vec_env, norm_obs=cfg.policy.normalize_observations, norm_reward=cfg.normalize_reward,
                        clip_obs=cfg.policy.clip_observations, gamma=cfg.ppo.gamma,
                        epsilon=cfg.policy.observation_epsilon)


def train(cfg: TrainPPOConfig) -> PeriodicEvaluation:
    """Train and write the checkpoints; returns the evaluation callback (its history)."""
    if cfg.env is None:
        raise ValueError("--env.type=NAME is required (a LeRobot env type, e.g. door)")
    torch.set_num_threads(cfg.torch_threads)
    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    policy = PPOPolicy(configure_policy(cfg))
    vec_env = make_vec_env(cfg)
    try:
        (cfg.output_dir / "train_config.json").write_text(json.dumps(
            {"env_type": cfg.env.type, "env": _jsonable(asdict(cfg.env)), "policy": _jsonable(asdict(cfg.policy)),
             "ppo": asdict(cfg.ppo), "eval": asdict(cfg.eval), "n_envs": cfg.n_envs, "vec_env": cfg.vec_env,
             "normalize_reward": cfg.normalize_reward, "seed": cfg.seed}, indent=2))
        hyperparameters = asdict(cfg.ppo)
        total_timesteps = hyperparameters.pop("total_timesteps")
        model = PPO("MlpPolicy", vec_env, policy_kwargs=actor_critic_kwargs(cfg.policy), seed=cfg.seed,
                    device="cpu", verbose=0, **hyperparameters)
        callback = PeriodicEvaluation(policy, cfg, vec_env)
        model.learn(total_timesteps, callback=callback, progress_bar=cfg.progress_bar)
        callback.write_info()
        return callback
    finally:
        vec_env.close()


def _jsonable(value):
    """Dataclass dicts with enums and features (PolicyFeature, NormalizationMode) as plain JSON values."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    return str(value)


def main() -> None:
    # force: an import has already configured the root logger (at WARNING), which swallowed the eval lines.
    logging.basicConfig(level=logging.INFO, format="%(message)s", force=True)
    register_third_party_plugins()
    train(draccus.parse(TrainPPOConfig))


if __name__ == "__main__":
    main()
