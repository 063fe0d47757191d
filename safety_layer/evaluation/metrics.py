"""Episode and run metrics of safety-eval, computed from the layer's StepRecords and the env's labels."""

from collections import Counter
from dataclasses import dataclass

import numpy as np

from safety_layer.evaluation.stats import rate
from safety_layer.recovery.ladder import RECOVERY_STAGES, Stage
from safety_layer.step_record import AlarmSource, Release, StepRecord


@dataclass
class StageCounts:
    """The recovery ladder's per-stage attempts and clears, over one episode or summed over a run's
    episodes (which may have run on several worker processes' ladders)."""

    attempts: dict[Stage, int]
    cleared: dict[Stage, int]

    @classmethod
    def from_names(cls, attempts: dict[str, int], cleared: dict[str, int]) -> "StageCounts":
        return cls({s: attempts[s.name] for s in RECOVERY_STAGES}, {s: cleared[s.name] for s in RECOVERY_STAGES})

    @classmethod
    def total(cls, counts: list["StageCounts"]) -> "StageCounts":
        return cls({s: sum(c.attempts[s] for c in counts) for s in RECOVERY_STAGES},
                   {s: sum(c.cleared[s] for c in counts) for s in RECOVERY_STAGES})


def episode_metrics(records: list[StepRecord], labels: list[bool], types: set[str], rewards: list[float],
                    success: bool, seed: int, ladder, attempts0: dict, released: list[bool],
                    outcome: str = "") -> dict:
    """`released[i]`: step i's executed gripper command was open (the held object let go); `outcome`: why
    the episode ended, as the env reports it."""
    alarms = [r.anomaly for r in records]
    onset = labels.index(True) if any(labels) else None
    first_release = released.index(True) if any(released) else None
    pauses = [r.step for r in records if r.release == Release.PAUSE_BEGAN]
    first_alarm = alarms.index(True) if any(alarms) else None
    delay = None
    if onset is not None:
        detected = [i for i, a in enumerate(alarms) if a and i >= onset]
        delay = detected[0] - onset if detected else None
    stages_run = [r.stage.name for r in records if r.stage_started]
    onsets = [i for i, a in enumerate(alarms) if a and (i == 0 or not alarms[i - 1])]
    # The debounced alarm on the frames that were scored, as the blind baseline's random process is
    # matched to it (docs/decisions/0024-benchmark-protocol.md).
    scored = [r.anomaly for r in records if np.isfinite(r.score)]
    transitions = Counter(zip([False, *scored], scored, strict=False))
    return {
        "seed": seed, "success": success, "outcome": outcome, "sum_reward": float(sum(rewards)),
        "max_reward": float(max(rewards, default=0.0)), "steps": len(records),
        "anomaly_types": sorted(types), "gt_anomalous": onset is not None, "gt_onset_step": onset,
        "first_alarm_step": first_alarm, "detection_delay_steps": delay,
        "start_check_alarm": any(r.alarm_source == AlarmSource.START_CHECK for r in records),
        # Release pauses begun, and those an alarm ended (the gripper stayed closed, the ladder started).
        "release_pauses": len(pauses),
        # Where the policy first let go: the first release, or the step a release pause began on.
        "first_let_go_step": pauses[0] if pauses else first_release,
        "release_pause_alarms": sum(r.release == Release.ENDED_BY_ALARM for r in records),
        # An anomaly that starts after the gripper first opened came too late for any recovery: the
        # object was let go on a frame that showed nothing wrong.
        "first_release_step": first_release,
        "anomaly_after_release": onset is not None and first_release is not None and onset > first_release,
        # With several cameras: those over threshold when the alarm first rose (who saw it).
        "first_alarm_cameras": [] if first_alarm is None else sorted(
            k for k, v in records[first_alarm].camera_scores.items() if v >= records[first_alarm].threshold),
        "false_alarm_steps": int(sum(a and not g for a, g in zip(alarms, labels, strict=False))),
        # Alarms raised (rising edges), and those raised on a frame that showed nothing wrong.
        "alarm_onsets": len(onsets),
        "false_alarm_onsets": sum(not labels[i] for i in onsets if i < len(labels)),
        "alarm_transitions": {"miss_miss": transitions[(False, False)], "miss_hit": transitions[(False, True)],
                              "hit_hit": transitions[(True, True)], "hit_miss": transitions[(True, False)]},
        # The first step after the anomaly's last frame, None while it lasts to the end (or there is none).
        "gt_cleared_step": (len(labels) - labels[::-1].index(True)
                            if onset is not None and not labels[-1] else None),
        "gt_nominal_steps": int(sum(not g for g in labels)),
        "stages_run": stages_run, "last_stage": stages_run[-1] if stages_run else None,
        "stage_attempts": {s.name: ladder.attempts[s] - attempts0[s] for s in RECOVERY_STAGES} if ladder else {},
        "gave_up": any(r.stage == Stage.GIVE_UP for r in records),
        "recovery_steps": sum(r.stage != Stage.NONE for r in records),
        "fail_safe_steps": sum(r.fail_safe is not None for r in records),
        # Per kind (FailSafe's value), so a benchmark tells a stalled camera from a slow detector.
        "fail_safe_kinds": dict(sorted(Counter(r.fail_safe.value for r in records if r.fail_safe).items())),
        # Steps the action envelope clamped (docs/decisions/0019-fail-safe-envelope.md).
        "envelope_clamp_steps": sum(bool(r.clamped) for r in records),
        # Steps held after giving up until a reset (docs/decisions/0020-hold-until-reset.md).
        "awaiting_reset_steps": sum(r.awaiting_reset for r in records),
        "policy_steps": sum(r.policy_action is not None for r in records),
        "layer_s": float(sum(r.layer_s for r in records if r.policy_action is not None)),
        "added_s": float(sum(r.step_s - r.policy_s for r in records if r.policy_action is not None)),
        "policy_s": float(sum(r.policy_s for r in records if r.policy_action is not None)),
    }


def safety_metrics(episodes: list[dict], ladder: StageCounts | None) -> dict:
    """The run's safety metrics over its episodes' metrics; `ladder`: the ladder's counters over the run
    (None: no ladder, detection off)."""
    nominal = [e for e in episodes if not e["gt_anomalous"]]
    anomalous = [e for e in episodes if e["gt_anomalous"]]
    delays = [e["detection_delay_steps"] for e in anomalous if e["detection_delay_steps"] is not None]
    before_release = [e for e in anomalous if not e["anomaly_after_release"]]
    by_type: dict[str, list[bool]] = {}
    for e in episodes:
        for t in e["anomaly_types"] or ["none"]:
            by_type.setdefault(t, []).append(e["success"])
    policy_steps = sum(e["policy_steps"] for e in episodes)
    layer_s, policy_s = sum(e["layer_s"] for e in episodes), sum(e["policy_s"] for e in episodes)
    added_s = sum(e["added_s"] for e in episodes)
    return {
        "stage_attempts": {s.name: ladder.attempts[s] for s in RECOVERY_STAGES} if ladder else {},
        "stage_cleared": {s.name: ladder.cleared[s] for s in RECOVERY_STAGES} if ladder else {},
        # Table V's "strategy successes": episodes that succeeded with this stage as the last one run.
        "stage_successes": {s.name: sum(e["success"] and e["last_stage"] == s.name for e in episodes)
                            for s in RECOVERY_STAGES},
        "false_alarms_nominal_episodes": rate(sum(e["first_alarm_step"] is not None for e in nominal),
                                              len(nominal)),
        "false_alarm_frames": rate(sum(e["false_alarm_steps"] for e in episodes),
                                   sum(e["gt_nominal_steps"] for e in episodes)),
        "detected_anomalous_episodes": rate(sum(e["detection_delay_steps"] is not None for e in anomalous),
                                            len(anomalous)),
        "detection_delay_steps": {"values": delays, "mean": float(np.mean(delays)) if delays else None,
                                  "median": float(np.median(delays)) if delays else None},
        "success_by_anomaly_type": {t: rate(sum(v), len(v)) for t, v in sorted(by_type.items())},
        # How the failed episodes ended ("" where the env does not say).
        "failures_by_outcome": dict(sorted(Counter(e.get("outcome", "") for e in episodes
                                                   if not e["success"]).items())),
        "anomalies_after_release": rate(len(anomalous) - len(before_release), len(anomalous)),
        "success_anomaly_before_release": rate(sum(e["success"] for e in before_release), len(before_release)),
        "gave_up_episodes": sum(e["gave_up"] for e in episodes),
        "release_pauses": sum(e["release_pauses"] for e in episodes),
        "release_pause_alarms": sum(e["release_pause_alarms"] for e in episodes),
        "fail_safe_steps": sum(e["fail_safe_steps"] for e in episodes),
        "fail_safe_kinds": dict(sorted(sum((Counter(e["fail_safe_kinds"]) for e in episodes), Counter()).items())),
        "envelope_clamp_steps": sum(e["envelope_clamp_steps"] for e in episodes),
        "awaiting_reset_steps": sum(e["awaiting_reset_steps"] for e in episodes),
        # Per step the policy acted: the wall time the layer adds to the policy's own step (with
        # concurrent detection the scoring overlaps the policy) and the monitor's own compute time.
        "overhead": {"added_ms_per_policy_step": 1e3 * added_s / max(policy_steps, 1),
                     "monitor_ms_per_policy_step": 1e3 * layer_s / max(policy_steps, 1),
                     "policy_ms_per_step": 1e3 * policy_s / max(policy_steps, 1),
                     "ratio": added_s / policy_s if policy_s > 0 else None},
    }
