"""The steps of `safety-demo`, each a console script whose outputs the next step reads, cached so that a
rerun resumes where the last one stopped.

Expert demos -> policy training -> nominal and labelled anomalous policy rollouts -> detector -> success
model -> a safety-bench run (the bare policy, the layer, a blind pause, on paired seeds) -> Rerun
replays of its most instructive episodes. A step is skipped when its output folder holds `.demo_done`;
delete that folder to redo the step.
"""

import json
import math
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from safety_layer.configs import resolve_preset_path
from safety_layer.demo.config import DemoConfig
from safety_layer.demo.instructive import InstructiveEpisode, pick_instructive
from safety_layer.demo.table import demo_table
from safety_layer.detector.data import SUCCESS_KEY
from safety_layer.detector.splits import held_out_count
from safety_layer.evaluation.bench.command import cpu_count
from safety_layer.evaluation.bench.protocol import load_protocol

# The share of the successful policy rollouts that calibrates the detector's threshold (the rest joins
# its bank).
CALIBRATION_FRACTION = 0.5
# Rough seconds per unit of work on an idle 2-core machine, for the ETA only: the fresh-clone run of
# docs/decisions/0029-demo-threshold.md (the two rollout recordings ran side by side there). The ETA
# rescales them by how long the finished steps actually took.
SECONDS_PER = {"expert_episode": 0.85, "rollout": 2.6, "anomalous_rollout": 5.4, "detector": 116.0,
               "success_model": 11.0, "bench_episode": 3.5, "replay": 30.0}
SECONDS_PER_POLICY_STEP = {"act": 0.78, "octo": 0.33}


def _script(name: str) -> str:
    """The console script installed beside this interpreter (its environment), else the one on PATH."""
    candidate = Path(sys.executable).parent / name
    found = str(candidate) if candidate.exists() else shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"console script {name!r} not found beside {sys.executable} or on PATH: "
                                "install safety_layer[bowl,octo] (bowl-record is lerobot_env_bowl's)")
    return found


@dataclass
class Step:
    name: str
    command: list[str] | Callable[[], list[str]]  # a callable decides from earlier steps' outputs
    output: Path  # the step counts as done when `output/.demo_done` exists
    estimate_s: float  # its rough duration, for the ETA
    # The command resumes from its own half-finished output (safety-bench's finished shards); else that
    # output is removed first.
    resumes: bool = False
    # Runs at the same time as the next step, each on one torch thread (the two rollout recordings: each
    # steps one env and one policy, so two of them fill two cores).
    with_next: bool = False

    def done(self) -> bool:
        return (self.output / ".demo_done").exists()

    def start(self, env: dict | None = None) -> subprocess.Popen:
        """Starts the step's command (with `env` added to this process's environment)."""
        if self.output.exists() and not self.resumes:
            shutil.rmtree(self.output)  # a half-finished output from an interrupted run
        command = self.command() if callable(self.command) else self.command
        tqdm.write(f"[run] {self.name}: {' '.join(command)}")
        return subprocess.Popen(command, env=None if env is None else {**os.environ, **env})

    def finish(self, process: subprocess.Popen, started: float) -> None:
        """Waits for the command; marks the step done, with its wall time since `started`, once it exited 0."""
        if process.wait() != 0:
            raise subprocess.CalledProcessError(process.returncode, process.args)
        self.output.mkdir(parents=True, exist_ok=True)
        (self.output / ".demo_done").write_text(f"{time.perf_counter() - started:.1f} s\n")


def _successful_rollout_lengths(data: Path) -> np.ndarray:
    """Frames of each successful nominal policy rollout (read without decoding video)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    table = LeRobotDataset("local/demo_nominal", root=data / "nominal", download_videos=False).hf_dataset
    columns = table.select_columns(["episode_index", SUCCESS_KEY]).with_format("numpy")[:]
    episodes = np.asarray(columns["episode_index"]).reshape(-1)
    success = np.asarray(columns[SUCCESS_KEY]).reshape(len(episodes), -1).any(axis=1)
    return np.array([np.sum(episodes == ep) for ep in np.unique(episodes) if success[episodes == ep].any()])


def fewest_calibration_frames(lengths: np.ndarray, fraction: float) -> int:
    """The fewest frames the detector's calibration split of these episodes can hold: as many episodes
    as `split_episodes` holds out, the shortest ones (0 below the 2 episodes a split needs)."""
    if len(lengths) < 2:
        return 0
    return int(np.sort(lengths)[:held_out_count(len(lengths), fraction)].sum())


def _success_model_source(data: Path, min_successes: int) -> list[str]:
    """The policy's own nominal rollouts, as in the paper; the expert demos' starts (all successful) when
    a short training schedule left the policy with too few successes to fit a GMM on."""
    n_successful = len(_successful_rollout_lengths(data))
    if n_successful >= min_successes:
        return ["--dataset.repo_id=local/demo_nominal", f"--dataset.root={data / 'nominal'}"]
    tqdm.write(f"[note] the policy succeeded in {n_successful} nominal rollouts (< {min_successes}): "
               "fitting the success model on the expert demos' start poses instead")
    return ["--dataset.repo_id=local/demo_expert", f"--dataset.root={data / 'expert'}"]


def _detector_rollouts(data: Path, false_alarm_rate: float, rollout_false_alarm_rate: float) -> list[str]:
    """The policy's successful nominal rollouts join the bank and calibrate the threshold, as in the
    paper. When a short schedule left too few of them for the held-out half to certify the false-alarm
    rates (ceil(1 / rate) - 1 frames, whichever episodes the split holds out, and as many episodes for the
    per-episode rate), the bank and threshold come from the expert demos alone."""
    lengths = _successful_rollout_lengths(data)
    frames_needed = math.ceil(1 / false_alarm_rate) - 1
    episodes_needed = math.ceil(1 / rollout_false_alarm_rate) - 1
    held_episodes = held_out_count(len(lengths), CALIBRATION_FRACTION) if len(lengths) >= 2 else 0
    if fewest_calibration_frames(lengths, CALIBRATION_FRACTION) < frames_needed or held_episodes < episodes_needed:
        tqdm.write(f"[note] {len(lengths)} successful nominal rollouts ({int(lengths.sum())} frames) cannot "
                   f"calibrate a {false_alarm_rate} false-alarm rate per frame and {rollout_false_alarm_rate} per "
                   f"episode (a held-out half needs {frames_needed} frames and {episodes_needed} episodes): "
                   "the detector's bank and threshold come from the expert demos alone")
        return []
    return ["--rollouts.repo_id=local/demo_nominal", f"--rollouts.root={data / 'nominal'}",
            f"--threshold.calibration_fraction={CALIBRATION_FRACTION}"]


def _camera_flags(keys: list[str], motion_key: str | None) -> list[str]:
    if not keys:
        raise ValueError("detector_camera_keys needs at least one camera key")
    if len(keys) == 1:
        return [f"--camera_key={keys[0]}"]
    return [f"--camera_keys=[{','.join(keys)}]"] + ([] if motion_key is None else [f"--motion.camera_key={motion_key}"])


def _policy_schedule(cfg: DemoConfig, recipe: Path) -> tuple[list[str], float]:
    """lerobot-train's schedule flags (none: the recipe's own, unless policy_steps is set) and its
    estimated duration."""
    spec = yaml.safe_load(recipe.read_text())
    per_step = SECONDS_PER_POLICY_STEP.get(spec.get("policy", {}).get("type"), 0.5)
    if cfg.policy_steps is None:
        return [], int(spec["steps"]) * per_step
    n = cfg.policy_steps
    decay = [f"--policy.scheduler_decay_steps={n}"] if "scheduler_decay_steps" in spec.get("policy", {}) else []
    return [f"--steps={n}", *decay, f"--save_freq={n}"], n * per_step


def policy_path(cfg: DemoConfig) -> Path:
    return cfg.output_dir.resolve() / "policy/checkpoints/last/pretrained_model"


def bench_dir(cfg: DemoConfig) -> Path:
    return cfg.output_dir.resolve() / "bench"


def artifact_flags(cfg: DemoConfig) -> list[str]:
    """The policy, detector and success model flags every evaluation of this demo takes."""
    out = cfg.output_dir.resolve()
    # A conformal point, never max-F1: that alarms on most nominal frames of this scene
    # (docs/decisions/0001-detector-recipe.md); the demo's per-episode one, docs/decisions/0029-demo-threshold.md.
    return [f"--policy.path={policy_path(cfg)}", f"--detector.path={out / 'detector'}",
            f"--detector.threshold={cfg.detector_threshold}", f"--success_model.path={out / 'success_model'}"]


def build_steps(cfg: DemoConfig) -> list[Step]:
    """Every step up to the evaluation; the replays depend on its results (`replay_steps`)."""
    out = cfg.output_dir.resolve()
    data, ckpt = out / "datasets", out / "policy"
    record = _script("bowl-record")
    policy_config = resolve_preset_path("policy", cfg.policy_config).resolve()
    detector_config = resolve_preset_path("detector", cfg.detector_config).resolve()
    success_model_config = resolve_preset_path("safety", cfg.success_model_config).resolve()
    schedule, train_s = _policy_schedule(cfg, policy_config)
    protocol, protocol_path = load_protocol(cfg.protocol)
    suites = [s for s in protocol.suites if cfg.bench_suites is None or s.name in cfg.bench_suites]
    n_bench = sum(protocol.suite_episodes(s) * len(s.conditions) for s in suites)
    workers = cfg.workers or cpu_count()
    policy = policy_path(cfg)
    return [
        Step("record expert demos", [record, f"--root={data / 'expert'}", f"--n_episodes={cfg.n_expert_episodes}",
                                     f"--seed={cfg.seed}", "--repo_id=local/demo_expert", "--keep_failures=false",
                                     *cfg.env_flags],
             data / "expert", cfg.n_expert_episodes * SECONDS_PER["expert_episode"]),
        Step("train the policy", [_script("lerobot-train"), f"--config_path={policy_config}",
                                  "--dataset.repo_id=local/demo_expert", f"--dataset.root={data / 'expert'}",
                                  *schedule, f"--output_dir={ckpt}", "--job_name=demo"],
             ckpt, train_s),
        Step("record nominal policy rollouts", [record, f"--root={data / 'nominal'}", f"--policy.path={policy}",
                                                f"--n_episodes={cfg.n_nominal_rollouts}", f"--seed={cfg.seed + 10_000}",
                                                "--repo_id=local/demo_nominal", *cfg.env_flags],
             data / "nominal", cfg.n_nominal_rollouts * SECONDS_PER["rollout"], with_next=True),
        Step("record anomalous policy rollouts", [record, f"--root={data / 'anomalous'}", f"--policy.path={policy}",
                                                  f"--n_episodes={cfg.n_anomalous_rollouts}",
                                                  f"--seed={cfg.seed + 20_000}", f"--anomalies={cfg.anomalies}",
                                                  "--repo_id=local/demo_anomalous", *cfg.env_flags],
             data / "anomalous", cfg.n_anomalous_rollouts * SECONDS_PER["anomalous_rollout"]),
        Step("train the detector", lambda: [_script("safety-train-detector"), f"--config_path={detector_config}",
                                            "--dataset.repo_id=local/demo_expert", f"--dataset.root={data / 'expert'}",
                                            *_detector_rollouts(data, cfg.detector_false_alarm_rate,
                                                                cfg.detector_rollout_false_alarm_rate),
                                            "--val.repo_id=local/demo_anomalous", f"--val.root={data / 'anomalous'}",
                                            f"--threshold.false_alarm_rate={cfg.detector_false_alarm_rate}",
                                            "--threshold.rollout_false_alarm_rate="
                                            f"{cfg.detector_rollout_false_alarm_rate}",
                                            *_camera_flags(cfg.detector_camera_keys,
                                                           cfg.detector_motion_camera_key),
                                            f"--output_dir={out / 'detector'}"],
             out / "detector", SECONDS_PER["detector"]),
        Step("fit the success model", lambda: [_script("safety-fit-success-model"),
                                               f"--config_path={success_model_config}",
                                               *_success_model_source(data, cfg.min_policy_successes),
                                               f"--output_dir={out / 'success_model'}"],
             out / "success_model", SECONDS_PER["success_model"]),
        Step("evaluate: the bare policy, the layer and a blind pause on paired seeds",
             [_script("safety-bench"), f"--protocol={protocol_path}", "--split=dev", f"--output_dir={bench_dir(cfg)}",
              f"--workers={workers}", *([f"--suites={','.join(s.name for s in suites)}"] if cfg.bench_suites else []),
              f"--env.type={cfg.env_type}", *cfg.env_flags, *artifact_flags(cfg)],
             bench_dir(cfg), n_bench * SECONDS_PER["bench_episode"] / workers, resumes=True),
    ]


def replay_steps(cfg: DemoConfig, picks: list[InstructiveEpisode]) -> list[Step]:
    """One safety-eval episode per pick, from the pick's seed (paired seeding replays the bench's episode,
    docs/decisions/0010-paired-episodes.md), with its Rerun recording; all at once, since each is
    mostly a process's start-up."""
    protocol, _ = load_protocol(cfg.protocol)
    steps = []
    for pick in picks:
        anomalies = protocol.suite(pick.suite).anomalies
        steps.append(Step(f"replay the {pick.kind.replace('_', ' ')} episode (seed {pick.seed})",
                          [_script("safety-eval"), f"--env.type={cfg.env_type}", *cfg.env_flags, f"--seed={pick.seed}",
                           "--eval.n_episodes=1", "--safety=true", "--rerun=true",
                           *([f"--anomalies={anomalies}"] if anomalies else []), *artifact_flags(cfg),
                           f"--output_dir={replay_dir(cfg, pick)}"],
                          replay_dir(cfg, pick), SECONDS_PER["replay"], with_next=pick is not picks[-1]))
    return steps


def replay_dir(cfg: DemoConfig, pick: InstructiveEpisode) -> Path:
    return cfg.output_dir.resolve() / "episodes" / pick.kind


class Progress:
    """The demo's overall progress line: steps done, elapsed time, and an ETA from the remaining steps'
    estimates scaled by how the finished ones compared with theirs."""

    def __init__(self, steps: list[Step]):
        self.steps, self.started, self.spent, self.estimated_done = steps, time.perf_counter(), 0.0, 0.0

    def finished(self, steps: list[Step], elapsed: float) -> None:
        """Steps that ran at once took `elapsed` together; their estimates are for one at a time."""
        self.spent += elapsed
        self.estimated_done += sum(s.estimate_s for s in steps)

    def line(self, index: int) -> str:
        remaining = sum(s.estimate_s for s in self.steps[index:] if not s.done())
        scale = self.spent / self.estimated_done if self.estimated_done else 1.0
        return (f"[safety-demo {index + 1}/{len(self.steps)}] {self.steps[index].name}; elapsed "
                f"{_minutes(time.perf_counter() - self.started)}, ETA {_minutes(remaining * scale)}")


def _minutes(seconds: float) -> str:
    return f"{int(seconds // 60)} min {int(seconds % 60):02d} s"


def _groups(steps: list[Step]) -> list[list[int]]:
    """The steps' indices in the groups that run at once (a step with `with_next` joins the next one's)."""
    groups, current = [], []
    for i, step in enumerate(steps):
        current.append(i)
        if not step.with_next:
            groups.append(current)
            current = []
    return groups + ([current] if current else [])


def run_steps(steps: list[Step]) -> None:
    progress = Progress(steps)
    for group in _groups(steps):
        todo = []
        for i in group:
            if steps[i].done():
                tqdm.write(f"[cached] {steps[i].name}: {steps[i].output}")
            else:
                tqdm.write(progress.line(i))
                todo.append(i)
        started = time.perf_counter()
        env = {"OMP_NUM_THREADS": "1"} if len(todo) > 1 else None
        processes = [(steps[i], steps[i].start(env)) for i in todo]
        try:
            for step, process in processes:
                step.finish(process, started)
        finally:  # a failed step stops the ones running beside it
            for _, process in processes:
                if process.poll() is None:
                    process.terminate()
        if todo:
            progress.finished([steps[i] for i in todo], time.perf_counter() - started)


def run_demo(cfg: DemoConfig) -> str:
    """Runs (or resumes) the demo; returns what it prints at the end: the table and the episodes to open."""
    protocol, _ = load_protocol(cfg.protocol)
    run_steps(build_steps(cfg))
    report = json.loads((bench_dir(cfg) / "report.json").read_text())
    anomaly_suite = next(s.name for s in protocol.suites if s.anomalies == cfg.anomalies)
    picks = pick_instructive(bench_dir(cfg), anomaly_suite, protocol.nominal_suite, protocol.unsafe_outcomes)
    if cfg.replay_instructive:
        run_steps(replay_steps(cfg, picks))
    summary = [demo_table(report, protocol.nominal_suite, anomaly_suite),
               f"Every metric, with intervals: {bench_dir(cfg) / 'report.md'}", "", "Episodes to open:"]
    for pick in picks:
        where = (f"rerun {replay_dir(cfg, pick) / 'rerun' / 'episode_000.rrd'}" if cfg.replay_instructive
                 else f"safety-eval --seed={pick.seed} --eval.n_episodes=1 ... --rerun=true")
        summary.append(f"- {pick.kind.replace('_', ' ')} (suite `{pick.suite}`, seed {pick.seed}): {pick.why}\n    {where}")
    if not picks:
        summary.append("- none: no episode recovered, failed after an alarm, or alarmed on a nominal run")
    text = "\n".join(summary) + "\n"
    (cfg.output_dir / "summary.md").write_text(text)
    return text
