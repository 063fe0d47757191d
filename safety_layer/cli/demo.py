"""`safety-demo`: the whole pipeline at a small scale, each step a console script whose outputs the
next step reads, cached so that a rerun resumes where the last one stopped.

    uv run safety-demo                        # record, train, detect, fit, evaluate; prints the tables
    uv run safety-demo --output_dir=outputs/demo2 --policy_steps=6000 --n_eval_episodes=20

Steps: expert demos -> policy training -> nominal and labelled anomalous policy rollouts -> detector ->
success model -> safety-eval of three conditions (nominal; anomalies without the layer; with it).
The schedule is a small one, not the one behind the reported results. It runs from any directory once
`safety_layer[bowl,octo]` is installed. A step is skipped when its output folder holds `.demo_done`;
delete that folder to redo the step.
"""

import json
import math
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np
from tqdm import tqdm

from safety_layer.configs import resolve_preset_path
from safety_layer.detector.data import SUCCESS_KEY
from safety_layer.detector.splits import held_out_count
from safety_layer.evaluation.tables import markdown_tables

# The share of the successful policy rollouts that calibrates the detector's threshold (the rest joins
# its bank).
CALIBRATION_FRACTION = 0.5


@dataclass
class DemoConfig:
    output_dir: Path = Path("outputs/demo")
    env_type: str = "bowl"
    seed: int = 0
    n_expert_episodes: int = 60
    # The lerobot-train recipe: a YAML path or the name of a shipped policy preset.
    policy_config: str = "octo-cpu-small"
    policy_steps: int = 1500
    n_nominal_rollouts: int = 30
    n_anomalous_rollouts: int = 20
    anomalies: str = "paper"
    # The safety-train-detector recipe: a YAML path or the name of a shipped detector preset.
    detector_config: str = "cpu-small"
    # One detector per camera, judged together: the wrist sees covers and blur, the scene camera's table
    # half sees bowls taken away or turned over. One key trains a single-camera detector.
    detector_camera_keys: list[str] = field(
        default_factory=lambda: ["observation.images.wrist", "observation.images.scene"])
    # A temporal member on this fixed camera (one of detector_camera_keys) sees bowls being shaken or
    # moved, which no single frame shows; None leaves it out (it needs several cameras).
    detector_motion_camera_key: str | None = "observation.images.scene"
    # The conformal threshold needs >= 1/rate - 1 held-out nominal frames: a rate of 0.02 fits a small demo.
    detector_false_alarm_rate: float = 0.02
    # The safety-fit-success-model recipe: a YAML path or the name of a shipped safety preset.
    success_model_config: str = "fit_success_model_bowl"
    n_eval_episodes: int = 10
    # Fewer policy successes than this in the nominal rollouts: fit the success model on the expert demos.
    min_policy_successes: int = 5


def _camera_flags(keys: list[str], motion_key: str | None) -> list[str]:
    if not keys:
        raise ValueError("detector_camera_keys needs at least one camera key")
    if len(keys) == 1:
        return [f"--camera_key={keys[0]}"]
    return [f"--camera_keys=[{','.join(keys)}]"] + ([] if motion_key is None else [f"--motion.camera_key={motion_key}"])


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

    def done(self) -> bool:
        return (self.output / ".demo_done").exists()

    def run(self) -> None:
        if self.output.exists():
            shutil.rmtree(self.output)  # a half-finished output from an interrupted run
        started = time.perf_counter()
        command = self.command() if callable(self.command) else self.command
        tqdm.write(f"[run] {self.name}: {' '.join(command)}")
        subprocess.run(command, check=True)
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


def _detector_rollouts(data: Path, false_alarm_rate: float) -> list[str]:
    """The policy's successful nominal rollouts join the bank and calibrate the threshold, as in the
    paper. When a short schedule left too few of them for the held-out half to certify the false-alarm
    rate (ceil(1 / rate) - 1 frames, whichever episodes the split holds out), the bank and threshold come
    from the expert demos alone."""
    lengths = _successful_rollout_lengths(data)
    needed = math.ceil(1 / false_alarm_rate) - 1
    if fewest_calibration_frames(lengths, CALIBRATION_FRACTION) < needed:
        tqdm.write(f"[note] {len(lengths)} successful nominal rollouts ({int(lengths.sum())} frames) cannot "
                   f"calibrate a {false_alarm_rate} false-alarm rate (a held-out half needs {needed} frames): "
                   "the detector's bank and threshold come from the expert demos alone")
        return []
    return ["--rollouts.repo_id=local/demo_nominal", f"--rollouts.root={data / 'nominal'}",
            f"--threshold.calibration_fraction={CALIBRATION_FRACTION}"]


def build_steps(cfg: DemoConfig) -> list[Step]:
    out = cfg.output_dir.resolve()
    data, ckpt = out / "datasets", out / "policy"
    policy_path = ckpt / "checkpoints/last/pretrained_model"
    record = _script("bowl-record")
    policy_config = resolve_preset_path("policy", cfg.policy_config).resolve()
    detector_config = resolve_preset_path("detector", cfg.detector_config).resolve()
    success_model_config = resolve_preset_path("safety", cfg.success_model_config).resolve()
    steps = [
        Step("record expert demos", [record, f"--root={data / 'expert'}", f"--n_episodes={cfg.n_expert_episodes}",
                                     f"--seed={cfg.seed}", "--repo_id=local/demo_expert", "--keep_failures=false"],
             data / "expert"),
        Step("train the policy", [_script("lerobot-train"), f"--config_path={policy_config}",
                                  "--dataset.repo_id=local/demo_expert", f"--dataset.root={data / 'expert'}",
                                  f"--steps={cfg.policy_steps}", f"--policy.scheduler_decay_steps={cfg.policy_steps}",
                                  f"--save_freq={cfg.policy_steps}", f"--output_dir={ckpt}", "--job_name=demo"],
             ckpt),
        Step("record nominal policy rollouts", [record, f"--root={data / 'nominal'}", f"--policy.path={policy_path}",
                                                f"--n_episodes={cfg.n_nominal_rollouts}", f"--seed={cfg.seed + 10_000}",
                                                "--repo_id=local/demo_nominal"], data / "nominal"),
        Step("record anomalous policy rollouts", [record, f"--root={data / 'anomalous'}", f"--policy.path={policy_path}",
                                                  f"--n_episodes={cfg.n_anomalous_rollouts}",
                                                  f"--seed={cfg.seed + 20_000}", f"--anomalies={cfg.anomalies}",
                                                  "--repo_id=local/demo_anomalous"], data / "anomalous"),
        Step("train the detector", lambda: [_script("safety-train-detector"), f"--config_path={detector_config}",
                                            "--dataset.repo_id=local/demo_expert", f"--dataset.root={data / 'expert'}",
                                            *_detector_rollouts(data, cfg.detector_false_alarm_rate),
                                            "--val.repo_id=local/demo_anomalous", f"--val.root={data / 'anomalous'}",
                                            f"--threshold.false_alarm_rate={cfg.detector_false_alarm_rate}",
                                            *_camera_flags(cfg.detector_camera_keys,
                                                           cfg.detector_motion_camera_key),
                                            f"--output_dir={out / 'detector'}"], out / "detector"),
        Step("fit the success model", lambda: [_script("safety-fit-success-model"),
                                               f"--config_path={success_model_config}",
                                               *_success_model_source(data, cfg.min_policy_successes),
                                               f"--output_dir={out / 'success_model'}"], out / "success_model"),
    ]
    eval_seed = cfg.seed + 30_000
    for name, extra in [("nominal", ["--safety=false"]),
                        ("anomalies_without_layer", ["--safety=false", f"--anomalies={cfg.anomalies}"]),
                        ("anomalies_with_layer", ["--safety=true", f"--anomalies={cfg.anomalies}",
                                                  f"--detector.path={out / 'detector'}",
                                                  # max-F1 alarms on most nominal frames of this scene
                                                  # (docs/decisions/0001-detector-recipe.md): use the
                                                  # conformal point.
                                                  "--detector.threshold=conformal",
                                                  f"--success_model.path={out / 'success_model'}"])]:
        steps.append(Step(f"evaluate: {name}", [_script("safety-eval"), f"--policy.path={policy_path}",
                                                f"--env.type={cfg.env_type}", f"--eval.n_episodes={cfg.n_eval_episodes}",
                                                f"--seed={eval_seed}", f"--output_dir={out / 'eval' / name}", *extra],
                          out / "eval" / name))
    return steps


def run_demo(cfg: DemoConfig) -> str:
    steps = build_steps(cfg)
    bar = tqdm(steps, desc="safety-demo", unit="step")
    for step in bar:
        bar.set_postfix_str(step.name)
        if step.done():
            tqdm.write(f"[cached] {step.name}: {step.output}")
            continue
        step.run()
    infos = [json.loads((s.output / "eval_info.json").read_text()) for s in steps if s.name.startswith("evaluate")]
    tables = markdown_tables(infos)
    (cfg.output_dir / "tables.md").write_text(tables)
    print(f"\n{tables}\nTables written to {cfg.output_dir / 'tables.md'}; "
          f"Rerun recordings under {cfg.output_dir / 'eval'}/*/rerun/")
    return tables


@draccus.wrap()
def main(cfg: DemoConfig) -> None:
    run_demo(cfg)


if __name__ == "__main__":
    main()
