"""Pools Table IV over seed sets: success per condition, with 95% Wilson intervals, for the seed_S
folders that `eval/reproduce.sh` writes (OUT/RUN/seed_S/{nominal,paper_without,paper_with,nominal_with}).
Where both runs of a comparison were made with paired episodes (safety-eval's default,
docs/decisions/0010-paired-episodes.md), it also pairs them episode by episode: which outcomes the
layer changed, and the exact McNemar p-value.

    uv run python eval/pooled_table.py eval/results/table4_octo

`--baseline OTHER` also pairs each seed set's runs with the layer (`paper_with`, `nominal_with`) with the
same-named runs in OTHER/seed_S, e.g. the same policy under the layer's previous settings.
"""

import argparse
import json
from pathlib import Path

from safety_layer.evaluation.stats import mcnemar_p, paired_comparison, wilson_interval


def _before_release(episode: dict) -> bool | None:
    """Anomalous episodes whose anomaly began before the gripper first opened (None: not recorded)."""
    if "anomaly_after_release" not in episode:
        return None
    return episode["gt_anomalous"] and not episode["anomaly_after_release"]


# (condition folder, row label, which of its episodes count: None for all)
ROWS = [("nominal", "Nominal, without the layer", None),
        ("paper_without", "`paper` anomalies, without the layer", None),
        ("paper_with", "`paper` anomalies, with the layer", None),
        ("nominal_with", "Nominal, with the layer", None),
        ("paper_without", "`paper`, anomaly began before the gripper opened, without the layer", _before_release),
        ("paper_with", "`paper`, anomaly began before the gripper opened, with the layer", _before_release)]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="the OUT folder holding seed_*/ condition folders")
    parser.add_argument("--baseline", type=Path, default=None,
                        help="another OUT folder whose seed_*/paper_with and nominal_with to pair these runs with")
    args = parser.parse_args(argv)
    seed_dirs = sorted(args.out.glob("seed_*"))
    if not seed_dirs:
        raise SystemExit(f"no seed_* folders in {args.out}: run eval/reproduce.sh first")
    print(f"| Condition | {' | '.join(d.name for d in seed_dirs)} | pooled |")
    print(f"|---|{'---|' * len(seed_dirs)}---|")
    for name, label, counts in ROWS:
        cells, k_all, n_all = [], 0, 0
        for d in seed_dirs:
            path = d / name / "eval_info.json"
            episodes = json.loads(path.read_text())["per_episode"] if path.is_file() else []
            selected = [True] * len(episodes) if counts is None else [counts(e) for e in episodes]
            if not episodes or None in selected or not any(selected):
                cells.append("-")
                continue
            episodes = [e for e, keep in zip(episodes, selected, strict=True) if keep]
            k, n = sum(e["success"] for e in episodes), len(episodes)
            k_all, n_all = k_all + k, n_all + n
            cells.append(f"{100 * k / n:.0f} %" if counts is None else f"{100 * k / n:.0f} % ({n} ep.)")
        if not n_all:
            continue  # a condition none of the seed sets ran
        lo, hi = (100 * b for b in wilson_interval(k_all, n_all))
        pooled = f"**{k_all}/{n_all}** ({100 * k_all / n_all:.1f} %) [{lo:.1f}, {hi:.1f}]"
        print(f"| {label} | {' | '.join(cells)} | {pooled} |")
    print_paired(seed_dirs, args.baseline)


# (without the layer, with it): the comparisons that pair episode by episode
PAIRS = [("nominal", "nominal_with"), ("paper_without", "paper_with")]


def print_paired(seed_dirs: list[Path], other: Path | None = None) -> None:
    rows = []
    # (row label, the baseline run's folder for a seed set's folder, the treated run's name)
    pairs = [(f"`{baseline}` -> `{treated}`", lambda d, b=baseline: d / b, treated) for baseline, treated in PAIRS]
    if other is not None:
        pairs += [(f"`{other.name}/{name}` -> `{name}`", lambda d, n=name: other / d.name / n, name)
                  for name in ("paper_with", "nominal_with")]
    for label, baseline_dir, treated in pairs:
        paths = [(baseline_dir(d) / "eval_info.json", d / treated / "eval_info.json") for d in seed_dirs]
        runs = [[json.loads(path.read_text()) for path in pair] for pair in paths if all(p.is_file() for p in pair)]
        if not runs or not all(info["safety"].get("paired_episodes") for run in runs for info in run):
            continue
        parts = [paired_comparison(b["per_episode"], t["per_episode"]) for b, t in runs]
        total = {k: sum(p[k] for p in parts) for k in ("n", "both", "only_treated", "only_baseline", "neither",
                                                       "untouched", "untouched_differing")}
        gained, lost = total["only_treated"], total["only_baseline"]
        rows.append(f"| {label} | {total['n']} | {total['both']} | {gained} | {lost} | "
                    f"{total['neither']} | {mcnemar_p(gained, lost):.2g} | {total['untouched']} "
                    f"({total['untouched_differing']}) |")
    if rows:
        print("\nPaired episodes (pooled over the seed sets):\n")
        print("| Runs | Episodes | Succeeded in both | Only with the layer | Only without | Neither | McNemar p | "
              "No alarm (of those, ended differently) |")
        print("|---|---|---|---|---|---|---|---|")
        print("\n".join(rows))


if __name__ == "__main__":
    main()
