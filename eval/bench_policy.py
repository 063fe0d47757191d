"""`select_action` latency of a LeRobot policy checkpoint at batch 1 on the bowl scene (CPU).

    uv run python eval/bench_policy.py --policy_path=CKPT [--threads 1] [--steps 100]

Times the policy's own `select_action` on preprocessed observations of a nominal rollout (the policy
drives), median and 90th percentile in ms; processors and the env are not timed.
"""

import argparse
import json
import time

import numpy as np
import torch
from lerobot_env_bowl.configuration_bowl import BowlEnvConfig
from lerobot_env_bowl.env import BowlEnv
from lerobot_env_bowl.record import PolicyActor

EPISODE_STEPS = BowlEnvConfig().episode_length  # a bare BowlEnv has no TimeLimit


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy_path", required=True)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--target_colour", default=None, help="for single-task policies, e.g. blue")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    actor = PolicyActor.from_checkpoint(args.policy_path, BowlEnvConfig(target_colour=args.target_colour))
    env = BowlEnv(target_colour=args.target_colour)
    times, seed, episode_steps = [], 0, 0
    obs, _ = env.reset(seed=seed)
    actor.reset()
    while len(times) < args.steps:
        batch = actor.pre(actor.lerobot_observation(obs, env.task_description))
        start = time.perf_counter()
        with torch.no_grad():
            action = actor.policy.select_action(batch)
        times.append(time.perf_counter() - start)
        action = actor.env_post({"action": actor.post(action)})["action"][0].cpu().numpy()
        obs, _, terminated, truncated, _ = env.step(action)
        episode_steps += 1
        if terminated or truncated or episode_steps >= EPISODE_STEPS:
            seed, episode_steps = seed + 1, 0
            obs, _ = env.reset(seed=seed)
            actor.reset()
    env.close()
    ms = 1e3 * np.asarray(times[5:])  # the first calls warm up caches (MiniLM runs once per instruction)
    result = {"policy": args.policy_path, "threads": args.threads, "steps": len(ms),
              "median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90))}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
