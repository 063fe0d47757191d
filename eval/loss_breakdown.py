"""Where a run's lost episodes were lost, from each episode's .rrd (safety-eval --rerun=true): the
ground-truth anomaly label per step (`/env/anomaly`) and the layer's decisions (`/events`).

    uv run python eval/loss_breakdown.py OUT/seed_S/paper_with [more run folders]

Each lost episode falls in the first group that fits:
- no alarm: the layer never raised one;
- alarm after letting go: the first alarm came after the gripper first opened (or a pause began);
- budget spent: h_max ran out; the alarms that began after the anomaly had ended are listed (false
  alarms on the views the policy reached after a hand-back);
- missed after recovery, anomaly over: the layer handed back and the policy let go once the label was
  clear, somewhere other than the target bowl;
- missed after recovery, anomaly still on: as above, with the label still set when it let go.
"""

import argparse
import json
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

RERUN = Path(sys.executable).parent / "rerun"
ALARM_START = re.compile(r"anomaly -> ER1|start check")


def rrd_rows(path: Path) -> tuple[dict[int, float], list[tuple[int, str]]]:
    """The `/env/anomaly` value per step, and the (step, text) of every event that starts a stage."""
    printed = subprocess.run([str(RERUN), "rrd", "print", "-vvv", str(path)], capture_output=True, text=True,
                             check=True, env={"RERUN_ANALYTICS": "0"}).stdout
    labels, events, entity = {}, [], None
    for line in printed.splitlines():
        if line.startswith("Chunk("):
            entity = line.split(" - ")[1].strip() if " - " in line else None
            continue
        cols = [c.strip(" │") for c in line.split("┆")]
        if len(cols) < 6 or not cols[4].isdigit():
            continue
        step = int(cols[4])
        if entity == "/env/anomaly":
            labels[step] = float(cols[5].strip("[] "))
        elif entity == "/events" and "->" in (text := " ".join(cols[5:])):
            events.append((step, text[text.find("[["):] if "[[" in text else text))
    return labels, sorted(events)


def classify(episode: dict) -> tuple[str, list[str]]:
    """The group of a lost episode, and details (the late false alarms of a spent budget)."""
    labels, events = rrd_rows(Path(episode["rrd_path"]))
    anomalous = [step for step, value in sorted(labels.items()) if value > 0]
    last_anomalous = anomalous[-1] if anomalous else -1
    let_go = episode.get("first_let_go_step", episode["first_release_step"])
    alarm = episode["first_alarm_step"]
    if alarm is None:
        return "no alarm", []
    if let_go is not None and alarm > let_go:
        return "alarm after letting go", []
    if episode["outcome"] == "step budget spent":
        late = [f"step {step}: {text[:80]}" for step, text in events
                if step > last_anomalous and ALARM_START.search(text)]
        return "budget spent", late
    released = episode["first_release_step"]
    still_on = released is not None and labels.get(released, 0.0) > 0
    return f"missed after recovery, anomaly {'still on' if still_on else 'over'}", []


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+", help="safety-eval output folders recorded with Rerun")
    args = parser.parse_args()
    groups: Counter = Counter()
    late_alarm_budgets = 0
    for run in args.runs:
        for episode in json.loads((run / "eval_info.json").read_text())["per_episode"]:
            if episode["success"]:
                continue
            group, late = classify(episode)
            groups[group] += 1
            late_alarm_budgets += bool(late)
            kind = ",".join(episode["anomaly_types"]) or "none"
            print(f"{run} episode {episode['episode_ix']} ({kind}, {episode['outcome']}): {group}")
            for line in late:
                print(f"    alarm after the anomaly ended, {line}")
    print("\n| Lost episodes | Count |\n|---|---|")
    for group, n in groups.most_common():
        print(f"| {group} | {n} |")
    print(f"\nBudgets spent with an alarm that began after the anomaly had ended: {late_alarm_budgets} "
          f"of {groups['budget spent']}")


if __name__ == "__main__":
    main()
