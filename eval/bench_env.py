"""Env throughput: control steps per second, physics plus rendering both cameras, on one CPU core.

    uv run python eval/bench_env.py [--env.type bowl|door] [--image_size 128] [--steps 1000]

Runs the env's scripted expert (episodes reset as they end, resets excluded from the timing) pinned to
a single core, and prints steps/s with and without rendering for comparison. For the door, "without
rendering" is its state-only mode (`obs_type=state`), the one RL training uses.
"""

import argparse
import os
import time

import numpy as np


def bench(image_size: int, steps: int, render: bool) -> float:
    from lerobot_env_bowl.env import BowlEnv
    from lerobot_env_bowl.expert import ScriptedExpert

    env = BowlEnv(image_size=image_size)
    if not render:
        env._observation = lambda: {"pixels": {}, "agent_pos": env._state()}
    seed, elapsed, done_steps = 0, 0.0, 0
    obs, _ = env.reset(seed=seed)
    expert = ScriptedExpert(env, seed=seed)
    while done_steps < steps:
        action = expert.act(obs if render else None)
        t0 = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - t0
        done_steps += 1
        if terminated or truncated:
            seed += 1
            obs, _ = env.reset(seed=seed)
            expert = ScriptedExpert(env, seed=seed)
    env.close()
    return done_steps / elapsed


def bench_door(image_size: int, steps: int, render: bool) -> float:
    from lerobot_env_door.env import DoorEnv
    from lerobot_env_door.expert import ScriptedExpert

    env = DoorEnv(image_size=image_size, obs_type="pixels_agent_pos" if render else "state")
    seed, elapsed, done_steps = 0, 0.0, 0
    obs, _ = env.reset(seed=seed)
    expert = ScriptedExpert(seed=seed)
    while done_steps < steps:
        action = expert.act(obs)
        t0 = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - t0
        done_steps += 1
        if terminated or truncated:
            seed += 1
            obs, _ = env.reset(seed=seed)
            expert = ScriptedExpert(seed=seed)
    env.close()
    return done_steps / elapsed


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env.type", dest="env_type", choices=("bowl", "door"), default="bowl")
    parser.add_argument("--image_size", type=int, default=128)
    parser.add_argument("--steps", type=int, default=1000)
    args = parser.parse_args(argv)
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    if args.env_type == "door":
        with_render = bench_door(args.image_size, args.steps, render=True)
        state_only = bench_door(args.image_size, args.steps, render=False)
        print(f"steps/s on one core, door, physics + wrist and scene cameras at {args.image_size}x{args.image_size}: "
              f"{with_render:.0f}")
        print(f"steps/s on one core, door, state only (obs_type=state, no rendering): {state_only:.0f}")
        print(f"rendering share of a step: {1 - with_render / state_only:.0%}")
        return
    with_render = bench(args.image_size, args.steps, render=True)
    physics_only = bench(args.image_size, args.steps, render=False)
    print(f"steps/s on one core, physics + wrist and scene cameras at {args.image_size}x{args.image_size}: "
          f"{with_render:.0f}")
    print(f"steps/s on one core, physics only (50 substeps per control step): {physics_only:.0f}")
    print(f"rendering share of a step: {1 - with_render / physics_only:.0%}")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
