"""The guarded-rollout success table (docs/rollout.md): the four runs of `eval/rollout_success.sh`
(nominal and `paper`, each without and with the layer, on the same seeds), with 95 % Wilson intervals
and the exact McNemar test of each pair, the layer's nominal ratio and its gain under `paper`.

    uv run python eval/rollout_success.py outputs/rollout_success

Reads OUT/episodes/{nominal,paper}/{without,with}/episodes_info.json (`safety-rollout-episodes`);
writes OUT/table.md and prints it.
"""

import argparse
import json
from pathlib import Path

from safety_layer.evaluation.stats import mcnemar_p, rate

SUITES = ("nominal", "paper")
UNSAFE = ("wrong_bowl", "table", "fell_off_table")


def load_run(path: Path) -> dict:
    info = json.loads(path.read_text())
    if not info.get("episodes"):
        raise ValueError(f"{path}: no episodes; rerun its safety-rollout-episodes command")
    return info


def _cell(episodes: list[dict]) -> str:
    r = rate(sum(e["success"] for e in episodes), len(episodes))
    low, high = r["ci95_pc"]
    return f"{r['k']}/{r['n']} ({r['pc']:.0f} %, {low:.0f}-{high:.0f})"


def success_table(out: Path) -> str:
    runs = {(s, c): load_run(out / "episodes" / s / c / "episodes_info.json") for s in SUITES for c in ("without", "with")}
    rows = ["| Suite | without the layer | with the layer | paired: gained / lost, McNemar p | unsafe endings without -> with | the guard |",
            "|---|---|---|---|---|---|"]
    success = {}
    for suite in SUITES:
        without, with_ = runs[suite, "without"]["episodes"], runs[suite, "with"]["episodes"]
        by_seed = {e["seed"]: e for e in without}
        if sorted(by_seed) != sorted(e["seed"] for e in with_):
            raise ValueError(f"{out / 'episodes' / suite}: the runs without and with the layer have different "
                             "seeds; run both with the same --seed and --n_episodes")
        gained = sum(e["success"] and not by_seed[e["seed"]]["success"] for e in with_)
        lost = sum(by_seed[e["seed"]]["success"] and not e["success"] for e in with_)
        unsafe = [sum(e["outcome"] in UNSAFE for e in run) for run in (without, with_)]
        success[suite] = [sum(e["success"] for e in run) / len(run) for run in (without, with_)]
        rows.append(f"| `{suite}` | {_cell(without)} | {_cell(with_)} | +{gained} / -{lost}, "
                    f"p = {mcnemar_p(gained, lost):.2g} | {unsafe[0]} -> {unsafe[1]} | {runs[suite, 'with']['guard']} |")
    nominal_without, nominal_with = success["nominal"]
    ratio = nominal_with / nominal_without if nominal_without else float("nan")
    gain = 100 * (success["paper"][1] - success["paper"][0])
    summary = (f"Nominal success with the layer is {ratio:.2f}x without it; under `paper` the layer gains "
               f"{gain:+.0f} points (targets: >= 0.95x, >= +25).")
    return "\n".join(rows) + "\n\n" + summary + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="eval/rollout_success.sh's OUT folder")
    args = parser.parse_args(argv)
    table = success_table(args.out)
    (args.out / "table.md").write_text(table)
    print(table, end="")


if __name__ == "__main__":
    main()
