"""Adds the release-pause counts (`release_pauses`, `release_pause_alarms`, `first_let_go_step`) to the
eval_info.json of runs made before safety-eval counted them, from the events in each episode's .rrd: a
pause began where the event says "release paused for N steps" (that version's wording); an alarm ended it
when ER1 started within the N steps after. Used once, on the preset's runs of seeds 200000-500000
(`pause_only/`, made with --rerun=true):

    python eval/results/octo/release_pause/add_pause_counts.py outputs/exp_pause2
"""

import json
import re
import subprocess
import sys
from pathlib import Path


def pause_counts(rrd: Path) -> tuple[list[tuple[int, int]], list[int]]:
    """(step, length) of each pause begun, and the steps on which ER1 started."""
    printed = subprocess.run(["uv", "run", "rerun", "rrd", "print", "-vvv", str(rrd)],
                             capture_output=True, text=True, check=True).stdout
    begins, alarms = [], []
    for line in printed.splitlines():
        cols = [c.strip() for c in line.split("┆")]
        if len(cols) < 7 or not cols[4].isdigit():
            continue
        step, text = int(cols[4]), cols[6]
        if match := re.search(r"release paused for (\d+) steps", text):
            begins.append((step, int(match.group(1))))
        if text.startswith("[[ER1]") and "anomaly -> ER1" in text:
            alarms.append(step)
    return begins, alarms


def main(root: Path) -> None:
    for info_path in sorted(root.glob("seed_[2345]00000/*/eval_info.json")):
        info = json.loads(info_path.read_text())
        for episode in info["per_episode"]:
            begins, alarms = pause_counts(Path(episode["rrd_path"]))
            episode["release_pauses"] = len(begins)
            episode["first_let_go_step"] = begins[0][0] if begins else episode["first_release_step"]
            episode["release_pause_alarms"] = sum(any(b < a <= b + n for a in alarms) for b, n in begins)
        for key in ("release_pauses", "release_pause_alarms"):
            info["safety"][key] = sum(e[key] for e in info["per_episode"])
        info_path.write_text(json.dumps(info, indent=2))
        print(info_path, info["safety"]["release_pauses"], info["safety"]["release_pause_alarms"], flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
