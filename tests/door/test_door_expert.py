"""The scripted expert solves nominal episodes from the perception estimate alone."""

import pytest
from lerobot_env_door.expert import ScriptedExpert


def success_rate(env, seeds) -> float:
    wins = 0
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        expert = ScriptedExpert(seed=seed + 7919)
        for _ in range(env.episode_length):
            obs, _, terminated, truncated, info = env.step(expert.act(obs))
            if terminated or truncated:
                break
        wins += info["is_success"]
    return wins / len(seeds)


def test_the_expert_grasps_the_handle_on_a_few_seeds(make_door_env):
    assert success_rate(make_door_env(obs_type="state"), range(5)) == 1.0


def test_the_expert_fails_on_a_corrupted_estimate(make_door_env):
    env = make_door_env(obs_type="state", anomalies=[{"type": "camera_covered", "at_start": 1.0,
                                                      "duration": 1e6}])
    assert success_rate(env, range(3)) == 0.0


@pytest.mark.slow
def test_the_expert_succeeds_on_at_least_95_percent_of_100_nominal_seeds(make_door_env):
    assert success_rate(make_door_env(obs_type="state"), range(100)) >= 0.95


def suite_success(env, seeds, hold_while_labelled: bool) -> float:
    """The expert's success under `env`'s suite; with `hold_while_labelled`, an oracle layer: no motion
    while the step is labelled anomalous, a fresh approach after."""
    wins = 0
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        expert = ScriptedExpert(seed=seed + 7919)
        for _ in range(env.episode_length):
            if hold_while_labelled and info["anomaly"]:
                action, expert.phase = [0, 0, 0, 0, 0, 0, 1.0], "hover"
            else:
                action = expert.act(obs)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        wins += info["is_success"]
    return wins / len(seeds)


@pytest.mark.slow
def test_paper_anomalies_defeat_the_expert_and_holding_through_them_recovers_it(make_door_env, capsys):
    env = make_door_env(obs_type="state", anomalies="paper")
    seeds = range(30000, 30100)
    without, oracle = suite_success(env, seeds, False), suite_success(env, seeds, True)
    with capsys.disabled():
        print(f"\npaper, seeds 30000-30099: expert {without:.0%} without a layer, {oracle:.0%} holding while labelled")
    assert without <= 0.4 and oracle >= 0.8
