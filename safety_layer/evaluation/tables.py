"""Tables IV and V of the paper, as markdown, from one or more eval_info dicts."""

from safety_layer.recovery.ladder import RECOVERY_STAGES, Stage

STAGE_LABELS = {Stage.ER1: "Pausing (ER1)", Stage.ER2: "Perturbation (ER2)", Stage.ER3: "Sampling (ER3)",
                Stage.GIVE_UP: "Giving up, holding still"}


def condition_name(info: dict) -> str:
    if not info["safety"]["anomalies"]:
        return "Nominal execution (without anomalies)" + (" with the safety layer" if info["safety"]["enabled"]
                                                          else "")
    return ("Execution in anomalous cases " +
            ("with detection and recovery" if info["safety"]["enabled"] else "w/o detection and recovery"))


def markdown_tables(infos: list[dict]) -> str:
    """Table IV (success per condition, 95% Wilson CI) and Table V (per-stage counts) for eval runs."""
    lines = ["| Condition | Success rate | 95% CI | Episodes |", "|---|---|---|---|"]
    for info in infos:
        o = info["overall"]
        lo, hi = o["pc_success_ci95"]
        lines.append(f"| {condition_name(info)} | {o['pc_success']:.1f}% | [{lo:.1f}, {hi:.1f}] | {o['n_episodes']} |")
    for info in infos:  # eval_info files from before this split have no such keys
        late, rest = info["safety"].get("anomalies_after_release"), info["safety"].get("success_anomaly_before_release")
        if late and late["n"]:
            lines.append(f"\n{condition_name(info)}: {late['k']}/{late['n']} anomalies began after the gripper first "
                         f"opened, too late for any recovery; success on the other {rest['n']}: {rest['pc']:.1f}% "
                         f"[{rest['ci95_pc'][0]:.1f}, {rest['ci95_pc'][1]:.1f}]")
    for info in infos:
        s = info["safety"]
        if not s["enabled"]:
            continue
        fa = s["false_alarms_nominal_episodes"]
        lines += ["", f"Recovery stages, {condition_name(info)}:", "",
                  "| Strategy | Number of attempts | Anomaly cleared | Strategy successes |", "|---|---|---|---|"]
        # eval_info files from before give-ups were counted have no GIVE_UP row
        lines += [f"| {STAGE_LABELS[st]} | {s['stage_attempts'][st.name]} | {s['stage_cleared'][st.name]} | "
                  f"{s['stage_successes'][st.name]} |" for st in RECOVERY_STAGES if st.name in s["stage_attempts"]]
        if fa["n"]:
            lines.append(f"\nFalse alarms on nominal episodes: {fa['k']}/{fa['n']} ({fa['pc']:.1f}%, 95% CI "
                         f"[{fa['ci95_pc'][0]:.1f}, {fa['ci95_pc'][1]:.1f}])")
    return "\n".join(lines) + "\n"
