"""The release check's effect, episode by episode, without rerunning whole conditions.

With paired episodes (safety-eval's default) an episode replays the same up to the layer's first
different decision, and the release check changes nothing before it first stops a release. So with the
check off, every episode it never stopped would end as it did. For each seed_S/{paper_with,nominal_with}
under OUT, this reruns only the episodes in which the check stopped a release, one
`safety-eval --eval.n_episodes=1 --seed=<that episode's seed> --release_check=false` each with the run's
own flags, and writes seed_S/<condition>_no_release_check/eval_info.json: the run's episodes with those
replaced. `eval/pooled_table.py OUT` then pairs the two.

    uv run python eval/release_counterfactual.py OUT --flags="--policy.path=CKPT --env.type=bowl --safety=true \\
        --detector.path=DET --detector.threshold=conformal --success_model.path=SM --hand_back_from_start=true"
"""

import argparse
import json
import shlex
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from safety_layer.cli.eval import wilson_interval

CONDITIONS = ("paper_with", "nominal_with")
SUFFIX = "_no_release_check"


def rerun_episode(episode: dict, flags: list[str], anomalies: str | None, out: Path) -> dict:
    """The episode replayed alone with the release check off (cached in `out`)."""
    info_path = out / "eval_info.json"
    if not info_path.is_file():
        out.mkdir(parents=True, exist_ok=True)
        command = ["uv", "run", "safety-eval", *flags, f"--seed={episode['seed']}", "--eval.n_episodes=1",
                   "--release_check=false", "--rerun=false", f"--output_dir={out}"]
        command += [f"--anomalies={anomalies}"] if anomalies else []
        with open(out / "eval.log", "w") as log:
            subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, check=True)
    replayed = json.loads(info_path.read_text())["per_episode"][0]
    if replayed["seed"] != episode["seed"]:
        raise RuntimeError(f"{info_path} replayed seed {replayed['seed']}, not {episode['seed']}")
    return {**replayed, "episode_ix": episode["episode_ix"]}


def counterfactual(run_dir: Path, flags: list[str], workers: int) -> None:
    info = json.loads((run_dir / "eval_info.json").read_text())
    if not info["safety"].get("paired_episodes"):
        raise SystemExit(f"{run_dir} was not run with paired episodes: its episodes cannot be replayed alone")
    stopped = [e for e in info["per_episode"] if e.get("release_check_alarms")]
    out = run_dir.parent / f"{run_dir.name}{SUFFIX}"
    anomalies = info["safety"]["anomalies"]
    with ThreadPoolExecutor(workers) as pool:
        replayed = list(pool.map(lambda e: rerun_episode(e, flags, anomalies, out / f"episode_{e['episode_ix']:03d}"),
                                 stopped))
    by_seed = {e["seed"]: e for e in replayed}
    episodes = [by_seed.get(e["seed"], e) for e in info["per_episode"]]
    k, n = sum(e["success"] for e in episodes), len(episodes)
    lo, hi = wilson_interval(k, n)
    derived = {"overall": {"pc_success": 100.0 * k / n, "pc_success_ci95": [100.0 * lo, 100.0 * hi], "n_episodes": n},
               "per_episode": episodes,
               "safety": {"enabled": True, "anomalies": anomalies, "paired_episodes": True,
                          "derived_from": str(run_dir), "replayed_episodes": sorted(by_seed)}}
    out.mkdir(parents=True, exist_ok=True)  # also where the check stopped nothing
    (out / "eval_info.json").write_text(json.dumps(derived, indent=2))
    won = sum(e["success"] and not by_seed[e["seed"]]["success"] for e in stopped)
    lost = sum(not e["success"] and by_seed[e["seed"]]["success"] for e in stopped)
    print(f"{run_dir}: {len(stopped)} episodes with a stopped release; success {info['overall']['pc_success']:.0f} % "
          f"with the check, {100.0 * k / n:.0f} % without; the check won {won} and lost {lost} of them")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="the OUT folder holding seed_*/ condition folders")
    parser.add_argument("--flags", required=True, help="the safety-eval flags of the runs, without --seed, "
                        "--eval.n_episodes, --output_dir and --anomalies")
    parser.add_argument("--workers", type=int, default=2, help="episodes replayed at a time")
    args = parser.parse_args()
    for seed_dir in sorted(args.out.glob("seed_*")):
        for condition in CONDITIONS:
            if (seed_dir / condition / "eval_info.json").is_file():
                counterfactual(seed_dir / condition, shlex.split(args.flags), args.workers)


if __name__ == "__main__":
    main()
