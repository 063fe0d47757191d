"""What the fail-safe checks cost per step: the action envelope and the stale-input check, on and off,
side by side in one run, plus the watchdog's hand-off of a call to its worker thread (the policy's and
the detector's, each once per step; docs/decisions/0019-fail-safe-envelope.md).

    uv run python eval/bench_fail_safe_overhead.py [--steps=2000] [--output=FILE.json]

The monitor judges bowl-sized observations (two 128x128 cameras, a 14-value state, preprocess_observation's
float CHW frames) with the shipped bowl preset, scored by a stub detector so the numbers are the layer's
own checks, not a network. The conditions alternate in blocks so that drift on a shared machine hits both.
"""

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from safety_layer.detector.debounce import NofMDebounce
from safety_layer.detector.scorer import AnomalyScorer
from safety_layer.evaluation.preset import resolve_preset
from safety_layer.monitor import SafetyMonitor
from safety_layer.watchdog import Watchdog

CAMERAS = ("observation.images.wrist", "observation.images.scene")


class StubScorer(AnomalyScorer):
    """A constant nominal score for each camera: the benchmark times the layer, not a detector."""

    threshold, start_threshold, state_keys = 1.0, None, ()

    @property
    def camera_keys(self):
        return CAMERAS

    @property
    def history_keys(self):
        return ()

    def score_views(self, views):
        return {key: np.array([0.1]) for key in CAMERAS}

    def make_debouncer(self):
        return NofMDebounce(2, 3)

    def reset(self):
        """No history."""

    def observe(self, views):
        """No history."""


def observations(n: int, seed: int = 0) -> list[dict]:
    """A moving arm: frames and the EE position change every step."""
    rng = np.random.default_rng(seed)
    out = []
    for step in range(n):
        state = np.zeros((1, 14), np.float32)
        state[0, :3] = [0.45 + 0.01 * np.sin(step / 5), 0.02 * np.cos(step / 7), 0.25]
        obs = {"observation.state": torch.from_numpy(state)}
        for key in CAMERAS:
            obs[key] = torch.from_numpy(rng.random((1, 3, 128, 128), dtype=np.float32))
        out.append(obs)
    return out


def time_steps(monitor: SafetyMonitor, obs: list[dict], actions: list[torch.Tensor]) -> float:
    """Seconds per step of observe + decide."""
    start = time.perf_counter()
    for o, a in zip(obs, actions, strict=True):
        if monitor.observe(o):
            monitor.decide(a)
        else:
            monitor.decide(None)
        if len(monitor.records) > 500:
            monitor.reset()
    return (time.perf_counter() - start) / len(obs)


def _noop() -> None:
    """The call whose hand-off is timed."""


def handoff_s(n: int) -> float:
    """Seconds the watchdog adds to one call: a no-op through its worker minus the same called inline."""
    watchdog = Watchdog("bench")
    watchdog.call(1.0, _noop)  # start the thread
    start = time.perf_counter()
    for _ in range(n):
        watchdog.call(1.0, _noop)
    through = (time.perf_counter() - start) / n
    start = time.perf_counter()
    for _ in range(n):
        _noop()
    watchdog.close()
    return through - (time.perf_counter() - start) / n


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per condition (default 2000)")
    parser.add_argument("--blocks", type=int, default=4, help="alternating blocks per condition (default 4)")
    parser.add_argument("--output", type=Path, default=None, help="also write the results to this JSON file")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.blocks < 1:
        parser.error("--steps and --blocks must be >= 1")
    torch.set_num_threads(1)
    preset = resolve_preset("bowl")
    preset = replace(preset, recovery=replace(preset.recovery, max_resets=0))  # no alarm is raised: no ER3
    off = replace(preset, envelope=replace(preset.envelope, enabled=False),
                  stale_input=replace(preset.stale_input, enabled=False))
    monitors = {"on": SafetyMonitor(preset, StubScorer()), "off": SafetyMonitor(off, StubScorer())}
    per_block = max(1, args.steps // args.blocks)
    obs = observations(per_block)
    rng = np.random.default_rng(1)
    actions = [torch.from_numpy(rng.uniform(-0.06, 0.06, (1, 7)).astype(np.float32)) for _ in obs]
    seconds = {name: [] for name in monitors}
    for monitor in monitors.values():  # warm both
        monitor.reset()
        time_steps(monitor, obs[:20], actions[:20])
    for _ in range(args.blocks):
        for name, monitor in monitors.items():
            monitor.reset()
            seconds[name].append(time_steps(monitor, obs, actions))
    on_ms, off_ms = (1e3 * float(np.median(seconds[n])) for n in ("on", "off"))
    handoff_ms = 1e3 * handoff_s(args.steps)
    result = {
        "steps_per_condition": per_block * args.blocks,
        "monitor_ms_per_step": {"checks_on": on_ms, "checks_off": off_ms},
        "envelope_and_stale_ms_per_step": on_ms - off_ms,
        "ratio_on_over_off": on_ms / off_ms,
        "watchdog_handoff_ms_per_call": handoff_ms,
        # The policy's and the detector's calls each go through a watchdog once per step.
        "fail_safe_ms_per_step": on_ms - off_ms + 2 * handoff_ms,
        "clamped_steps_on": sum(bool(r.clamped) for r in monitors["on"].records),
    }
    for monitor in monitors.values():
        monitor.detector_watchdog.close()
    print(json.dumps(result, indent=2))
    if args.output is not None:
        args.output.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
