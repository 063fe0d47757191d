"""The demo's table: success per suite and condition from a safety-bench report, with intervals and the
paired test against the bare policy, and the layer's gain over no layer and over a blind pause."""


def _cell(row: dict) -> str:
    s = row["success"]
    return f"{s['k']}/{s['n']} ({s['pc']:.0f} %, {s['ci95_pc'][0]:.0f}–{s['ci95_pc'][1]:.0f})"


def _paired(row: dict) -> str:
    vs = row.get("vs_no_layer")
    if not vs:
        return "–"
    t = vs["success"]
    return f"+{t['gained']}/−{t['lost']}, p={t['mcnemar_p']:.2g}"


def demo_table(report: dict, nominal: str, anomaly_suite: str) -> str:
    """Markdown: one row per condition, one column pair per suite (nominal first), then the gain line."""
    suites = list(dict.fromkeys(s for s in (nominal, *report["suites"]) if s in report["suites"]))
    conditions = list(dict.fromkeys(c for s in suites for c in report["suites"][s]["conditions"]))
    header = "| Condition | " + " | ".join(f"`{s}` success | vs no layer" for s in suites) + " | Unsafe endings (all suites) |"
    lines = [header, "|---|" + "---|---|" * len(suites) + "---|"]
    for c in conditions:
        cells = []
        for s in suites:
            row = report["suites"][s]["conditions"].get(c)
            cells += [_cell(row), _paired(row)] if row else ["–", "–"]
        unsafe = sum(report["suites"][s]["conditions"][c]["unsafe_endings"] for s in suites
                     if c in report["suites"][s]["conditions"])
        lines.append(f"| {c} | " + " | ".join(cells) + f" | {unsafe} |")
    rows = report["suites"].get(anomaly_suite, {}).get("conditions", {})
    if {"layer", "no_layer"} <= set(rows):
        gain = rows["layer"]["success"]["pc"] - rows["no_layer"]["success"]["pc"]
        line = f"\nUnder `{anomaly_suite}` the layer gains {gain:+.0f} points over no layer"
        if "blind" in rows:
            line += (f" and {rows['layer']['success']['pc'] - rows['blind']['success']['pc']:+.0f} over a blind "
                     "pause at the detector's own alarm rate (what waiting alone buys)")
        if nominal in report["suites"] and "no_layer" in report["suites"][nominal]["conditions"]:
            base = report["suites"][nominal]["conditions"]["no_layer"]["success"]["pc"]
            if base:
                line += f"; with the layer it reaches {rows['layer']['success']['pc'] / base:.2f}x nominal"
        lines.append(line + ".")
    return "\n".join(lines) + "\n"
