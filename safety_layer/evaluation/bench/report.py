"""The bench report: report.json (every number), report.md (the tables), plots/ and per_episode/, from
the finished shards and the run's metadata; nothing in it is measured anew, so a merge of shards from
several machines gives the same report as one run."""

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - after the headless backend is chosen

from safety_layer.evaluation.bench import metrics as m  # noqa: E402
from safety_layer.evaluation.bench.protocol import BenchProtocol  # noqa: E402


def gather(protocol: BenchProtocol, units: dict[tuple[int, str, str], list[dict]]) -> dict[str, dict[str, list[dict]]]:
    """{suite: {condition: episodes in seed order}} over the finished units, in the protocol's order."""
    cells: dict[str, dict[str, list[dict]]] = {}
    for suite in protocol.suites:
        for condition in suite.conditions:
            for k in sorted(k for k, s, c in units if (s, c) == (suite.name, condition)):
                cells.setdefault(suite.name, {}).setdefault(condition, []).extend(units[(k, suite.name, condition)])
    return cells


def _vs(baseline: list[dict] | None, treated: list[dict], unsafe: list[str]) -> dict | None:
    if baseline is None:
        return None
    return {"success": m.paired_test(baseline, treated, lambda e: e["success"]),
            "safe_endings": m.paired_test(baseline, treated, lambda e: not m.is_unsafe(e, unsafe))}


def build_report(protocol: BenchProtocol, units: dict, meta: dict) -> dict:
    cells = gather(protocol, units)
    unsafe, design = protocol.unsafe_outcomes, protocol.design_types
    nominal = cells.get(protocol.nominal_suite, {})
    budget = (m.tight_budget(nominal["no_layer"], protocol.tight_budget_factor) if "no_layer" in nominal else None)
    suites = {}
    for suite, conditions in cells.items():
        spec = protocol.suite(suite)
        baseline = conditions.get("no_layer")
        out = {}
        for condition, episodes in conditions.items():
            row = m.cell_metrics(episodes, unsafe, design)
            row["vs_no_layer"] = _vs(baseline, episodes, unsafe) if condition != "no_layer" else None
            tnr = m.cell_metrics(nominal[condition], unsafe, design)["rollout_tnr"] if condition in nominal else None
            row["balanced_accuracy"] = m.balanced_accuracy(row["rollout_tpr"], tnr) if tnr else None
            if suite == protocol.nominal_suite and "no_layer" in nominal:
                row["extra_s_per_nominal_episode"] = m.extra_seconds(nominal["no_layer"], episodes, meta["fps"])
            if spec.tight_budget and budget is not None:
                tight = [m.truncate(e, budget) for e in episodes]
                tight_base = [m.truncate(e, budget) for e in baseline] if baseline else None
                row["tight_budget"] = {**m.cell_metrics(tight, unsafe, design),
                                       "vs_no_layer": _vs(tight_base, tight, unsafe) if condition != "no_layer" else None}
            out[condition] = row
        seeds = [e["seed"] for e in next(iter(conditions.values()))]
        suites[suite] = {"anomalies": spec.anomalies, "seeds": [min(seeds), max(seeds)], "conditions": out}
    shares = {}
    for suite, conditions in cells.items():
        if suite == protocol.nominal_suite:
            continue
        for share in protocol.shares:
            if {share.layer, share.blind, share.oracle} <= set(conditions):
                shares.setdefault(suite, {})[share.layer] = m.detector_share(
                    conditions[share.layer], conditions[share.blind], conditions[share.oracle])
    held_out = {}
    for conditions in cells.values():
        for condition, episodes in conditions.items():
            held_out.setdefault(condition, []).extend(e for e in episodes if m.type_group(e, design) == "held_out")
    return {**meta, "median_nominal_steps": m.median_nominal_length(nominal["no_layer"]) if "no_layer" in nominal else None,
            "tight_budget_steps": budget, "suites": suites, "detector_share": shares,
            "held_out_types": {c: m.cell_metrics(v, unsafe, design) for c, v in held_out.items() if v}}


def _pc(r: dict | None) -> str:
    if not r or not r["n"]:
        return "–"
    return f"{r['k']}/{r['n']} ({r['pc']:.0f} %, {r['ci95_pc'][0]:.0f}–{r['ci95_pc'][1]:.0f})"


def _p(vs: dict | None, key: str) -> str:
    if vs is None:
        return "–"
    t = vs[key]
    return f"+{t['gained']}/−{t['lost']}, p={t['mcnemar_p']:.2g}"


def _num(value, fmt: str = ".2f") -> str:
    return "–" if value is None else format(value, fmt)


def markdown(report: dict) -> str:
    p = report["protocol"]
    lines = [f"# safety-bench: {p['name']} v{p['version']}, split `{report['split']}`", "",
             f"- protocol file: `{p['file']}` (sha256 `{p['sha256']}`)", f"- commit: `{report['commit']}`",
             f"- command: `{report['command']}`",
             f"- median nominal length (no layer): {_num(report['median_nominal_steps'], '.1f')} steps; "
             f"tight budget: {report['tight_budget_steps']} steps", "",
             "Success and safe endings with 95 % Wilson intervals; paired McNemar (exact) against `no_layer` on "
             "the same seeds: gained/lost episodes and p.", ""]
    for suite, s in report["suites"].items():
        lines += [f"## Suite `{suite}` (anomalies: {s['anomalies'] or 'none'}; seeds {s['seeds'][0]}–{s['seeds'][1]})", "",
                  "| Condition | Success | vs no layer | Safe endings | vs no layer | Unsafe | False alarms /100 nominal "
                  "| Rollout TPR | BA | Detection steps (median) | Detection fraction | Fails after clear |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for c, r in s["conditions"].items():
            lines.append(f"| {c} | {_pc(r['success'])} | {_p(r['vs_no_layer'], 'success')} | {_pc(r['safe_endings'])} "
                         f"| {_p(r['vs_no_layer'], 'safe_endings')} | {r['unsafe_endings']} "
                         f"| {_num(r['false_alarms_per_100_nominal'], '.1f')} | {_pc(r['rollout_tpr'])} "
                         f"| {_num(r['balanced_accuracy'])} | {_num(r['detection_steps_median'], '.1f')} "
                         f"| {_num(r['detection_fraction_mean'])} | {_pc(r['fails_after_clear'])} |")
        extra = {c: r["extra_s_per_nominal_episode"] for c, r in s["conditions"].items()
                 if "extra_s_per_nominal_episode" in r and c != "no_layer"}
        if extra:
            lines += ["", "Median extra seconds per nominal episode against no layer: " +
                      ", ".join(f"{c} {_num(v)}" for c, v in extra.items())]
        tight = {c: r["tight_budget"] for c, r in s["conditions"].items() if "tight_budget" in r}
        if tight:
            lines += ["", f"Tight budget ({report['tight_budget_steps']} steps):", "",
                      "| Condition | Success | vs no layer | Safe endings |", "|---|---|---|---|"]
            lines += [f"| {c} | {_pc(r['success'])} | {_p(r['vs_no_layer'], 'success')} | {_pc(r['safe_endings'])} |"
                      for c, r in tight.items()]
        staged = {c: r["stages"] for c, r in s["conditions"].items() if r.get("stages")}
        if staged:
            lines += ["", "Recovery stages (Table V): attempts / strategy successes (episodes won with the stage "
                      "as the last one run)", "", "| Stage | " + " | ".join(staged) + " |",
                      "|---|" + "---|" * len(staged)]
            lines += [f"| {stage} | " + " | ".join(f"{t[stage]['attempts']} / {t[stage]['successes']}"
                                                  for t in staged.values()) + " |"
                      for stage in next(iter(staged.values()))]
        for layer, share in report["detector_share"].get(suite, {}).items():
            ci = share["ci95"]
            lines += ["", f"Detector's share of the gain, ({layer} − blind) / (oracle − blind): "
                      f"{_num(share['share'])}" + (f" [{ci[0]:.2f}, {ci[1]:.2f}] (bootstrap over {share['n']} "
                                                    "paired seeds)" if ci else "")]
        lines.append("")
    if report["held_out_types"]:
        lines += ["## Anomaly types outside the design set (all suites pooled)", "",
                  "| Condition | Success | Safe endings | Rollout TPR |", "|---|---|---|---|"]
        lines += [f"| {c} | {_pc(r['success'])} | {_pc(r['safe_endings'])} | {_pc(r['rollout_tpr'])} |"
                  for c, r in report["held_out_types"].items()]
    return "\n".join(lines) + "\n"


def _bars(report: dict, key: str, path: Path) -> None:
    suites = list(report["suites"])
    fig, axes = plt.subplots(1, len(suites), figsize=(3.2 * len(suites), 3.2), squeeze=False)
    for ax, suite in zip(axes[0], suites, strict=True):
        rows = report["suites"][suite]["conditions"]
        values = [rows[c][key]["pc"] for c in rows]
        low = [v - rows[c][key]["ci95_pc"][0] for v, c in zip(values, rows, strict=True)]
        high = [rows[c][key]["ci95_pc"][1] - v for v, c in zip(values, rows, strict=True)]
        ax.bar(range(len(rows)), values, yerr=[low, high], capsize=3)
        ax.set_xticks(range(len(rows)), list(rows), rotation=60, ha="right", fontsize=7)
        ax.set_ylim(0, 100)
        ax.set_title(suite, fontsize=9)
    axes[0][0].set_ylabel(f"{key.replace('_', ' ')} (%)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_report(out: Path, protocol: BenchProtocol, units: dict, meta: dict) -> dict:
    out = Path(out)
    report = build_report(protocol, units, meta)
    (out / "report.json").write_text(json.dumps(report, indent=1))
    (out / "report.md").write_text(markdown(report))
    (out / "plots").mkdir(exist_ok=True)
    for key in ("success", "safe_endings"):
        _bars(report, key, out / "plots" / f"{key}.png")
    for suite, conditions in gather(protocol, units).items():
        (out / "per_episode" / suite).mkdir(parents=True, exist_ok=True)
        for condition, episodes in conditions.items():
            (out / "per_episode" / suite / f"{condition}.json").write_text(json.dumps(episodes, indent=1))
    return report
