"""Nominal success, instruction following and unseen phrasings of a LeRobot policy on the bowl scene.

    uv run python eval/policy_eval.py --policy_path=CKPT --n_episodes=50 --seed=100000

For each seeded scene the policy is run three times: with the scene's own instruction (nominal
success), with the same scene but an instruction naming another bowl (does it go where it is told?),
and with a held-out phrasing never seen in training. Prints rates with 95% Wilson intervals and writes
them to --output (JSON).
"""

import argparse
import json
import math
from pathlib import Path

import numpy as np
from lerobot_env_bowl.constants import BOWL_COLOURS
from lerobot_env_bowl.env import BowlEnv
from lerobot_env_bowl.record import PolicyActor
from tqdm import tqdm


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return (0.0, 0.0)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (100 * (centre - half), 100 * (centre + half))


def run(env: BowlEnv, actor: PolicyActor, seed: int, target_colour: str | None = None) -> tuple[bool, float]:
    obs, _ = env.reset(seed=seed, options={"target_colour": target_colour} if target_colour else None)
    actor.reset()
    for _ in range(200):
        obs, _, terminated, _, info = env.step(actor.act(obs, env.task_description))
        if terminated:
            break
    return bool(info["is_success"]), float(np.linalg.norm(env.apple_pos[:2] - env.target_bowl_pos[:2]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy_path", required=True)
    parser.add_argument("--n_episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=100_000)
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args()
    actor = PolicyActor.from_checkpoint(args.policy_path)
    env, heldout_env = BowlEnv(), BowlEnv(phrasings="heldout")
    results = {"nominal": [], "other_bowl": [], "heldout_phrasing": []}
    for i in tqdm(range(args.n_episodes), desc="policy eval", unit="scene"):
        seed = args.seed + i
        results["nominal"].append(run(env, actor, seed)[0])
        own = env.target_colour
        other = BOWL_COLOURS[(BOWL_COLOURS.index(own) + 1 + i % 2) % 3]
        results["other_bowl"].append(run(env, actor, seed, target_colour=other)[0])
        results["heldout_phrasing"].append(run(heldout_env, actor, seed)[0])
    summary = {}
    for name, outcomes in results.items():
        k, n = sum(outcomes), len(outcomes)
        summary[name] = {"pc_success": 100 * k / n, "ci95": wilson(k, n), "n": n}
        print(f"{name:>17}: {100 * k / n:5.1f}% [{summary[name]['ci95'][0]:.1f}, {summary[name]['ci95'][1]:.1f}] (n={n})")
    if args.output:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps({"policy": args.policy_path, "seed": args.seed, **summary}, indent=2))
    env.close()
    heldout_env.close()


if __name__ == "__main__":
    main()
