"""Faults in the evaluation loop around the layer: a Rerun recording that raises holds that step."""

from fault_kit import make_fault_layer
from lerobot.envs.factory import make_env, make_env_pre_post_processors
from reach_kit import ENV_TYPE, ReachEnvConfig

from safety_layer.evaluation.rollout import run_episode
from safety_layer.step_record import Decision, FailSafe


class FlakyRecorder:
    """Raises on one step's log, as a full disk or a dead viewer connection would."""

    def __init__(self, fail_at: int):
        self.fail_at, self.logged = fail_at, []

    def log_step(self, record, frames=None, env_anomaly=None, env_anomaly_type=""):
        if record.step == self.fail_at:
            raise OSError(28, "No space left on device")
        self.logged.append(record.step)


def test_a_rerun_logging_failure_holds_that_step_and_the_episode_goes_on():
    env_cfg = ReachEnvConfig()
    envs = make_env(env_cfg, n_envs=1, use_async_envs=False)
    env = next(iter(next(iter(envs.values())).values()))
    layer = make_fault_layer()
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=layer.policy.config)
    recorder = FlakyRecorder(fail_at=2)
    metrics = run_episode(env, layer, env_pre, env_post, seed=0, max_steps=8, recorder=recorder,
                          frames_out=None, env_type=ENV_TYPE)
    env.close()
    layer.close()
    held = layer.records[2]
    assert held.fail_safe == FailSafe.LOGGING_ERROR and "No space left on device" in held.fail_safe_detail
    assert held.decision == Decision.HOLD and held.executed_action[:3] == [0.0, 0.0, 0.0]
    assert all(r.fail_safe is None and r.decision == Decision.POLICY_ACTION for r in layer.records[3:])
    assert metrics["fail_safe_kinds"] == {"logging failed": 1} and recorder.logged[:3] == [0, 1, 3]
