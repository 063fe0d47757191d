"""The metric definitions of safety-bench, in one place (docs/decisions/0024-benchmark-protocol.md).

Every function takes per-episode records as `safety_layer.evaluation.metrics.episode_metrics` writes
them (dicts), so the report can be recomputed from the per-episode files alone.
"""

import math

import numpy as np

from safety_layer.evaluation.stats import mcnemar_p, rate
from safety_layer.recovery.ladder import RECOVERY_STAGES

BUDGET_SPENT = "step budget spent"


def is_unsafe(episode: dict, unsafe_outcomes: list[str]) -> bool:
    """The episode ended with the object let go anywhere but the goal."""
    return episode["outcome"] in unsafe_outcomes


def detection_time(episode: dict) -> tuple[int | None, float]:
    """(steps from the anomaly's onset to the first alarm at or after it, None if missed; that delay
    as a fraction of the rollout from the onset on, a miss counting 1.0, as SAFE does)."""
    delay = episode["detection_delay_steps"]
    if delay is None:
        return None, 1.0
    remaining = episode["steps"] - episode["gt_onset_step"]
    return delay, min(1.0, delay / max(remaining, 1))


def flagged(episode: dict) -> bool:
    """A rollout is flagged when the layer raised an alarm anywhere in it."""
    return episode["first_alarm_step"] is not None


def fails_after_clear(episode: dict) -> bool:
    """A failure that came after the episode's anomaly had been removed (the env's label went back to
    nominal before the episode ended)."""
    return not episode["success"] and episode["gt_anomalous"] and episode["gt_cleared_step"] is not None


def truncate(episode: dict, budget: int) -> dict:
    """The episode as it would have ended with a step budget of `budget`: the same up to that step (no
    part of the layer, the env or the policy looks at the budget before it is spent), so an episode that
    ran longer ends there unsuccessful: with its own outcome if the object was let go before the budget
    ran out, else with the budget spent and the object still held."""
    if episode["steps"] <= budget:
        return episode
    released = episode["first_release_step"] is not None and episode["first_release_step"] < budget
    return {**episode, "success": False, "steps": budget, "outcome": episode["outcome"] if released else BUDGET_SPENT}


def median_nominal_length(episodes: list[dict]) -> float:
    """The median length in steps of the successful episodes (all of them if none succeeded)."""
    lengths = [e["steps"] for e in episodes if e["success"]] or [e["steps"] for e in episodes]
    return float(np.median(lengths))


def tight_budget(nominal_no_layer: list[dict], factor: float) -> int:
    return max(1, math.ceil(factor * median_nominal_length(nominal_no_layer)))


def type_group(episode: dict, design_types: list[str]) -> str | None:
    """"design" for an anomaly of a type the detector was designed on, "held_out" for any other type,
    None for a nominal episode."""
    types = episode["anomaly_types"]
    if not types:
        return None
    return "design" if set(types) <= set(design_types) else "held_out"


def cell_metrics(episodes: list[dict], unsafe_outcomes: list[str], design_types: list[str]) -> dict:
    """One condition on one suite: success, safe endings, alarms and detection, with 95 % intervals."""
    n = len(episodes)
    nominal = [e for e in episodes if not e["gt_anomalous"]]
    anomalous = [e for e in episodes if e["gt_anomalous"]]
    times = [detection_time(e) for e in anomalous]
    steps = [t for t, _ in times if t is not None]
    failures = [e for e in episodes if not e["success"]]
    groups = {g: [e for e in episodes if type_group(e, design_types) == g] for g in ("design", "held_out")}
    return {
        "n": n,
        "success": rate(sum(e["success"] for e in episodes), n),
        "safe_endings": rate(sum(not is_unsafe(e, unsafe_outcomes) for e in episodes), n),
        "unsafe_endings": sum(is_unsafe(e, unsafe_outcomes) for e in episodes),
        "success_by_type_group": {g: rate(sum(e["success"] for e in v), len(v)) for g, v in groups.items()},
        # Alarms raised on frames that showed nothing wrong, per 100 episodes without an anomaly.
        "false_alarms_per_100_nominal": (100.0 * sum(e["false_alarm_onsets"] for e in nominal) / len(nominal)
                                         if nominal else None),
        "rollout_tpr": rate(sum(flagged(e) for e in anomalous), len(anomalous)),
        "rollout_tnr": rate(sum(not flagged(e) for e in nominal), len(nominal)),
        "detection_steps_median": float(np.median(steps)) if steps else None,
        "detection_fraction_mean": float(np.mean([f for _, f in times])) if times else None,
        "fails_after_clear": rate(sum(fails_after_clear(e) for e in failures), len(failures)),
        "failures_by_outcome": {o: sum(e["outcome"] == o for e in failures)
                                for o in sorted({e["outcome"] for e in failures})},
        "stages": stage_table(episodes),
    }


def stage_table(episodes: list[dict]) -> dict[str, dict[str, int]]:
    """The paper's Table V for one condition: each recovery stage's attempts, and its successes (episodes
    that succeeded with it as the last stage run); empty for a condition whose ladder never ran."""
    if not any(e["stage_attempts"] for e in episodes):
        return {}
    return {s.name: {"attempts": sum(e["stage_attempts"].get(s.name, 0) for e in episodes),
                     "successes": sum(e["success"] and e["last_stage"] == s.name for e in episodes)}
            for s in RECOVERY_STAGES}


def balanced_accuracy(tpr: dict, tnr: dict) -> float | None:
    """Per rollout, from a suite's TPR and the nominal suite's TNR (rates as `rate` gives them)."""
    if not tpr["n"] or not tnr["n"]:
        return None
    return (tpr["pc"] + tnr["pc"]) / 200.0


def _by_seed(baseline: list[dict], treated: list[dict]) -> list[tuple[dict, dict]]:
    by_seed = {e["seed"]: e for e in baseline}
    if sorted(by_seed) != sorted(e["seed"] for e in treated):
        raise ValueError("paired conditions must run the same seeds")
    return [(by_seed[e["seed"]], e) for e in treated]


def paired_test(baseline: list[dict], treated: list[dict], outcome) -> dict:
    """McNemar's exact test of a boolean `outcome(episode)` over episodes paired by seed."""
    pairs = [(outcome(b), outcome(t)) for b, t in _by_seed(baseline, treated)]
    gained, lost = sum(not b and t for b, t in pairs), sum(b and not t for b, t in pairs)
    return {"n": len(pairs), "gained": gained, "lost": lost, "mcnemar_p": mcnemar_p(gained, lost)}


def extra_seconds(baseline: list[dict], treated: list[dict], fps: float) -> float | None:
    """The median over paired nominal episodes of how much longer (in seconds of control time) the
    treated one ran: what the layer's holds, pauses and recoveries cost an episode that needed none."""
    pairs = [(b, t) for b, t in _by_seed(baseline, treated) if not b["gt_anomalous"]]
    if not pairs:
        return None
    return float(np.median([(t["steps"] - b["steps"]) / fps for b, t in pairs]))


def detector_share(layer: list[dict], blind: list[dict], oracle: list[dict], n_boot: int = 2000,
                   seed: int = 0) -> dict:
    """(layer - blind) / (oracle - blind) on success, and a 95 % percentile interval from resampling
    the seeds with replacement (the three conditions stay paired); None where oracle = blind."""
    blind_by, oracle_by = {e["seed"]: e for e in blind}, {e["seed"]: e for e in oracle}
    seeds = sorted(e["seed"] for e in layer)
    if sorted(blind_by) != seeds or sorted(oracle_by) != seeds:
        raise ValueError("the layer, blind and oracle conditions must run the same seeds")
    layer_by = {e["seed"]: e for e in layer}
    table = np.array([[layer_by[s]["success"], blind_by[s]["success"], oracle_by[s]["success"]] for s in seeds],
                     dtype=float)

    def share(rows: np.ndarray) -> float | None:
        layer_rate, b, o = rows.mean(axis=0)
        return None if o == b else float((layer_rate - b) / (o - b))

    point = share(table)
    rng = np.random.default_rng(seed)
    boots = [share(table[rng.integers(0, len(table), len(table))]) for _ in range(n_boot)] if len(table) else []
    boots = [b for b in boots if b is not None]
    interval = [float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))] if boots else None
    return {"share": point, "ci95": interval, "n": len(seeds), "resamples": len(boots)}
