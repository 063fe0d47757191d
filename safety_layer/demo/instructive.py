"""The episodes of a demo run worth opening in Rerun: a recovery that worked, one that did not, and a
false alarm, picked from a safety-bench run's per-episode records (seeds paired across conditions)."""

import json
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class InstructiveEpisode:
    kind: str  # "recovered", "not_recovered" or "false_alarm"
    suite: str
    condition: str
    seed: int
    why: str  # one line on what happened, from the episode's own record


def _episodes(bench_dir: Path, suite: str, condition: str) -> list[dict]:
    path = Path(bench_dir) / "per_episode" / suite / f"{condition}.json"
    return json.loads(path.read_text()) if path.is_file() else []


def _stages(episode: dict) -> str:
    return " -> ".join(episode.get("stages_run") or []) or "no stage"


def _anomaly_and_stages(episode: dict) -> str:
    return f"{', '.join(episode['anomaly_types']) or 'anomaly'}: {_stages(episode)}"


def pick_instructive(bench_dir: Path, anomaly_suite: str, nominal_suite: str, unsafe_outcomes: list[str],
                     layer: str = "layer", baseline: str = "no_layer") -> list[InstructiveEpisode]:
    """At most one episode of each kind, the first by seed:

    - recovered: an anomalous episode the bare policy lost and the layer won after recovering;
    - not_recovered: an anomalous episode the layer lost although it raised the alarm (an unsafe ending
      first, since that is the worse failure);
    - false_alarm: a nominal episode where the layer alarmed (one the bare policy won and the layer lost
      first, since that is what a false alarm costs).
    """
    picks = []
    bare = {e["seed"]: e for e in _episodes(bench_dir, anomaly_suite, baseline)}
    guarded = _episodes(bench_dir, anomaly_suite, layer)
    recovered = [e for e in guarded if e["success"] and e.get("stages_run")
                 and e["seed"] in bare and not bare[e["seed"]]["success"]]
    if recovered:
        e = recovered[0]
        picks.append(InstructiveEpisode(
            "recovered", anomaly_suite, layer, e["seed"],
            f"{_anomaly_and_stages(e)}, then success; without the layer: {bare[e['seed']]['outcome']}"))
    lost = [e for e in guarded if not e["success"] and e.get("first_alarm_step") is not None]
    lost.sort(key=lambda e: e["outcome"] not in unsafe_outcomes)  # unsafe endings first (a stable sort)
    if lost:
        e = lost[0]
        picks.append(InstructiveEpisode(
            "not_recovered", anomaly_suite, layer, e["seed"],
            f"{_anomaly_and_stages(e)}, ended {e['outcome']}"))
    bare_nominal = {e["seed"]: e for e in _episodes(bench_dir, nominal_suite, baseline)}
    alarmed = [e for e in _episodes(bench_dir, nominal_suite, layer) if e.get("false_alarm_onsets")]
    alarmed.sort(key=lambda e: e["success"] or not bare_nominal.get(e["seed"], {}).get("success"))  # costly first
    if alarmed:
        e = alarmed[0]
        picks.append(InstructiveEpisode(
            "false_alarm", nominal_suite, layer, e["seed"],
            f"nominal, {e['false_alarm_onsets']} false alarm(s), first at step {e['first_alarm_step']} on "
            f"{', '.join(e.get('first_alarm_cameras') or []) or 'a camera'}: {_stages(e)}, ended {e['outcome']}"))
    return picks
