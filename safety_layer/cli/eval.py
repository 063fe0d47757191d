"""`safety-eval`: lerobot-eval with the safety layer between policy and env, plus safety metrics.

    uv run safety-eval --policy.path=CKPT --env.type=bowl --eval.n_episodes=50 --seed=0 \
        --output_dir=OUT --safety=true --detector.path=DET --success_model.path=SM --anomalies=paper

Same flags and conventions as lerobot-eval (plugins registered, `preprocess_observation`, env and
policy processors), but episodes run one at a time so the layer can judge each frame before its
action and Rerun gets one recording per episode. `--safety=false` runs the same loop with detection
and recovery off (the gripper filter stays: it is part of executing the policy, as in the paper).
Writes OUT/eval_info.json (lerobot's `overall`/`per_episode` keys plus `safety`), OUT/tables.md
(Tables IV and V of the paper), OUT/rerun/episode_NNN.rrd and, with --videos=true, OUT/videos/.
"""

import json
import logging
import math
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import draccus
import numpy as np
import torch
from lerobot.configs import parser
from lerobot.configs.eval import EvalPipelineConfig
from lerobot.envs.factory import make_env, make_env_pre_post_processors
from lerobot.envs.utils import close_envs, preprocess_observation
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.utils.constants import ACTION
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot.utils.io_utils import write_video
from lerobot.utils.random_utils import set_seed
from scipy.stats import binomtest
from tqdm import trange

from safety_layer.layer import (
    RELEASE_PAUSE_EVENT,
    START_CHECK_EVENT,
    AnomalyScorer,
    SafetyLayer,
    SafetyLayerConfig,
    StepRecord,
)
from safety_layer.recovery.ladder import RECOVERY_STAGES, Stage
from safety_layer.recovery.success_model import SuccessModel
from safety_layer.rerun_log import EpisodeRecorder

REPO_ROOT = Path(__file__).resolve().parents[2]
STAGE_LABELS = {Stage.ER1: "Pausing (ER1)", Stage.ER2: "Perturbation (ER2)", Stage.ER3: "Sampling (ER3)",
                Stage.GIVE_UP: "Giving up, holding still until clear"}


@dataclass
class ArtifactPath:
    path: Path | None = None


@dataclass
class DetectorArtifact(ArtifactPath):
    # An operating point stored with the detector ("conformal", "conformal_rollout", "max_f1") or a
    # score; None = its default.
    threshold: str | None = None
    # Score in a worker process (`DetectorProcess`), so scoring and the policy do not take turns at
    # Python's GIL; false scores on a thread of this process.
    process: bool = True


@dataclass
class SafetyEvalPipelineConfig(EvalPipelineConfig):
    # Detection and recovery on (needs --detector.path, and --success_model.path for ER3).
    safety: bool = False
    # A detector directory written by safety-train-detector (one camera, or several with --camera_keys).
    detector: DetectorArtifact = field(default_factory=DetectorArtifact)
    # A success_model.json (or its directory) written by safety-fit-success-model.
    success_model: ArtifactPath = field(default_factory=ArtifactPath)
    # Anomaly suite passed to the env config's `anomalies` field (None: nominal episodes).
    anomalies: str | None = None
    # Layer preset (robot layout, filter, ladder); default: safety_layer/configs/safety/<env.type>_<policy.type>.yaml
    # if there is one, else safety_layer/configs/safety/<env.type>.yaml.
    safety_preset: Path | None = None
    # Score every n-th frame while nothing is amiss (the preset's `detection_stride`: 1 in bowl.yaml, 2 in
    # bowl_octo.yaml).
    detection_stride: int | None = None
    # After ER1/ER2 clear, return to a success-model start pose before handing back (the preset's
    # `recovery.hand_back_from_start`, default false): for policies that resume poorly mid-task.
    hand_back_from_start: bool | None = None
    # ER1's pause, s (the preset's `recovery.er1_hold_s`, 4.5 in the bowl preset).
    er1_hold_s: float | None = None
    # Let the first frame raise the alarm alone at the detector's `start` level (the preset's `start_check`,
    # default true; no effect with a detector that stores none).
    start_check: bool | None = None
    # Keep the gripper closed and raise the alarm when the frame about to let go is unlike nominal releases
    # (the preset's `release_check`, default false; no effect with a detector trained without one).
    release_check: bool | None = None
    # Hold still this long (s) with the gripper closed, judging frames, before letting go (the preset's
    # `release_pause_s`).
    release_pause_s: float | None = None
    # Reseed torch, numpy and random with each episode's seed (--seed + episode index, the env's seed too)
    # at its start. A stochastic policy (octo's diffusion head) then replays an episode the same whatever
    # ran before it, so conditions pair episode by episode: with and without the layer, an episode only
    # differs from the layer's first intervention on. False seeds once, as lerobot-eval does: an episode
    # that takes one more policy step then shifts every later one's noise. Deterministic policies (ACT)
    # give the same results either way.
    paired_episodes: bool = True
    # Write OUT/videos/eval_episode_N.mp4 for the first max_videos episodes.
    videos: bool = False
    max_videos: int = 10
    # Write one Rerun recording per episode to OUT/rerun/episode_NNN.rrd.
    rerun: bool = True


def wilson_interval(successes: int, n: int, z: float = 1.96) -> list[float]:
    """95% Wilson score interval for a binomial proportion, in [0, 1]; sane at 0 and n successes."""
    if n == 0:
        return [0.0, 1.0]
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [max(0.0, centre - half), min(1.0, centre + half)]


def _rate(k: int, n: int) -> dict:
    return {"n": n, "k": k, "pc": 100.0 * k / n if n else float("nan"),
            "ci95_pc": [100.0 * b for b in wilson_interval(k, n)]}


def resolve_preset(env_type: str, preset: Path | None = None, policy_type: str | None = None) -> SafetyLayerConfig:
    """The layer config from `preset`, else safety_layer/configs/safety/<env_type>_<policy_type>.yaml where one exists
    (settings for one policy on that env), else safety_layer/configs/safety/<env_type>.yaml; cwd first, then this repo."""
    names = ([f"{env_type}_{policy_type}.yaml"] if policy_type else []) + [f"{env_type}.yaml"]
    candidates = [preset] if preset else [root / "safety_layer/configs/safety" / name for root in (Path(), REPO_ROOT) for name in names]
    for path in candidates:
        if Path(path).is_file():
            return draccus.parse(SafetyLayerConfig, config_path=path, args=[])
    raise FileNotFoundError(f"no safety-layer preset at {[str(c) for c in candidates]}: pass "
                            f"--safety_preset=PATH (see safety_layer/configs/safety/bowl.yaml for the fields)")


def _lerobot_frames(observation: dict) -> dict[str, np.ndarray]:
    """Camera tensors (1, 3, H, W) in [0, 1] back to uint8 HWC for logging."""
    return {k: (v[0].permute(1, 2, 0).clamp(0, 1) * 255).round().to(torch.uint8).cpu().numpy()
            for k, v in observation.items()
            if k.startswith("observation.image") and isinstance(v, torch.Tensor) and v.ndim == 4}


def _info_value(info: dict, key: str, default):
    value = info.get(key)
    if value is None:
        return default
    return value[0] if isinstance(value, np.ndarray | list | tuple) else value


def _step_info(info: dict) -> dict:
    """The info of the step that just ran (a vector env may move an ended episode's into final_info)."""
    final = info.get("final_info")
    return final if isinstance(final, dict) and final else info


def _is_success(info: dict) -> bool:
    return bool(np.asarray(_step_info(info).get("is_success", False)).reshape(-1)[0])


def run_episode(env, layer: SafetyLayer, env_preprocessor, env_postprocessor, seed: int, max_steps: int,
                recorder: EpisodeRecorder | None, frames_out: list | None) -> dict:
    """One episode in a 1-env vector env; returns its per-episode metrics."""
    ladder = layer.monitor.ladder
    attempts0 = dict(ladder.attempts) if ladder else {}
    layer.reset(episode_seed=seed)
    observation, info = env.reset(seed=[seed])
    labels, types, rewards, success = [], set(), [], False
    for _ in range(max_steps):
        gt, gt_type = bool(_info_value(info, "anomaly", False)), str(_info_value(info, "anomaly_type", ""))
        labels.append(gt)
        if gt_type:
            types.add(gt_type)
        obs = preprocess_observation(observation)
        try:
            obs["task"] = list(env.call("task_description"))
        except (AttributeError, NotImplementedError):
            obs["task"] = [""]
        obs = env_preprocessor(obs)
        action = env_postprocessor({ACTION: layer.select_action(obs)})[ACTION]
        if recorder is not None:
            recorder.log_step(layer.records[-1], _lerobot_frames(obs), gt if "anomaly" in info else None, gt_type)
        if frames_out is not None:
            frames_out.append(env.call("render")[0])
        observation, reward, terminated, truncated, info = env.step(action.cpu().numpy())
        rewards.append(float(reward[0]))
        success = success or _is_success(info)
        if terminated[0] or truncated[0] or success:
            break
    # Why the episode ended, if the env says (the bowl env: success, wrong_bowl, table, fell_off_table).
    outcome = str(_info_value(_step_info(info), "outcome", ""))
    if not outcome and len(layer.records) >= max_steps:
        outcome = "step budget spent"
    gripper = layer.monitor.config.gripper
    released = [abs(r.gripper_filtered - gripper.open_value) < abs(r.gripper_filtered - gripper.closed_value)
                for r in layer.records]
    return episode_metrics(layer.records, labels, types, rewards, success, seed, ladder, attempts0, released,
                           outcome)


def episode_metrics(records: list[StepRecord], labels: list[bool], types: set[str], rewards: list[float],
                    success: bool, seed: int, ladder, attempts0: dict, released: list[bool],
                    outcome: str = "") -> dict:
    """`released[i]`: step i's executed gripper command was open (the held object let go); `outcome`: why
    the episode ended, as the env reports it."""
    alarms = [r.anomaly for r in records]
    onset = labels.index(True) if any(labels) else None
    first_release = released.index(True) if any(released) else None
    pauses = [r.step for r in records if f"; {RELEASE_PAUSE_EVENT}: hold still" in r.event]
    first_alarm = alarms.index(True) if any(alarms) else None
    delay = None
    if onset is not None:
        detected = [i for i, a in enumerate(alarms) if a and i >= onset]
        delay = detected[0] - onset if detected else None
    stage_names = {s.name for s in RECOVERY_STAGES}
    stages_run = [r.stage_name for r in records if "->" in r.event and r.stage_name in stage_names]
    return {
        "seed": seed, "success": success, "outcome": outcome, "sum_reward": float(sum(rewards)),
        "max_reward": float(max(rewards, default=0.0)), "steps": len(records),
        "anomaly_types": sorted(types), "gt_anomalous": onset is not None, "gt_onset_step": onset,
        "first_alarm_step": first_alarm, "detection_delay_steps": delay,
        "start_check_alarm": any(r.event.startswith(START_CHECK_EVENT) for r in records),
        # Steps about to let go that the release check judged, and those it stopped (ratio >= 1).
        "release_checks": sum(math.isfinite(r.release_ratio) for r in records),
        "release_check_alarms": sum(r.release_ratio >= 1.0 for r in records),
        # Release pauses begun, and those an alarm ended (the gripper stayed closed, the ladder started).
        "release_pauses": len(pauses),
        # Where the policy first let go: the first release, or the step a release pause began on.
        "first_let_go_step": pauses[0] if pauses else first_release,
        "release_pause_alarms": sum(r.event.startswith(f"{RELEASE_PAUSE_EVENT} alarm") for r in records),
        # An anomaly that starts after the gripper first opened came too late for any recovery: the
        # object was let go on a frame that showed nothing wrong.
        "first_release_step": first_release,
        "anomaly_after_release": onset is not None and first_release is not None and onset > first_release,
        # With several cameras: those over threshold when the alarm first rose (who saw it).
        "first_alarm_cameras": [] if first_alarm is None else sorted(
            k for k, v in records[first_alarm].camera_scores.items() if v >= records[first_alarm].threshold),
        "false_alarm_steps": int(sum(a and not g for a, g in zip(alarms, labels, strict=False))),
        "gt_nominal_steps": int(sum(not g for g in labels)),
        "stages_run": stages_run, "last_stage": stages_run[-1] if stages_run else None,
        "stage_attempts": {s.name: ladder.attempts[s] - attempts0[s] for s in RECOVERY_STAGES} if ladder else {},
        "gave_up": any(r.stage == Stage.GIVE_UP for r in records),
        "recovery_steps": sum(r.stage != Stage.NONE for r in records),
        "fail_safe_steps": sum(bool(r.fail_safe) for r in records),
        "policy_steps": sum(r.policy_action is not None for r in records),
        "layer_s": float(sum(r.layer_s for r in records if r.policy_action is not None)),
        "added_s": float(sum(r.step_s - r.policy_s for r in records if r.policy_action is not None)),
        "policy_s": float(sum(r.policy_s for r in records if r.policy_action is not None)),
    }


def safety_metrics(episodes: list[dict], ladder) -> dict:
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
        "false_alarms_nominal_episodes": _rate(sum(e["first_alarm_step"] is not None for e in nominal),
                                               len(nominal)),
        "false_alarm_frames": _rate(sum(e["false_alarm_steps"] for e in episodes),
                                    sum(e["gt_nominal_steps"] for e in episodes)),
        "detected_anomalous_episodes": _rate(sum(e["detection_delay_steps"] is not None for e in anomalous),
                                             len(anomalous)),
        "detection_delay_steps": {"values": delays, "mean": float(np.mean(delays)) if delays else None,
                                  "median": float(np.median(delays)) if delays else None},
        "success_by_anomaly_type": {t: _rate(sum(v), len(v)) for t, v in sorted(by_type.items())},
        # How the failed episodes ended ("" where the env does not say).
        "failures_by_outcome": dict(sorted(Counter(e.get("outcome", "") for e in episodes
                                                   if not e["success"]).items())),
        "anomalies_after_release": _rate(len(anomalous) - len(before_release), len(anomalous)),
        "success_anomaly_before_release": _rate(sum(e["success"] for e in before_release), len(before_release)),
        "gave_up_episodes": sum(e["gave_up"] for e in episodes),
        "release_check_alarms": sum(e["release_check_alarms"] for e in episodes),
        "release_pauses": sum(e["release_pauses"] for e in episodes),
        "release_pause_alarms": sum(e["release_pause_alarms"] for e in episodes),
        "fail_safe_steps": sum(e["fail_safe_steps"] for e in episodes),
        # Per step the policy acted: the wall time the layer adds to the policy's own step (with
        # concurrent detection the scoring overlaps the policy) and the monitor's own compute time.
        "overhead": {"added_ms_per_policy_step": 1e3 * added_s / max(policy_steps, 1),
                     "monitor_ms_per_policy_step": 1e3 * layer_s / max(policy_steps, 1),
                     "policy_ms_per_step": 1e3 * policy_s / max(policy_steps, 1),
                     "ratio": added_s / policy_s if policy_s > 0 else None},
    }


def mcnemar_p(gained: int, lost: int) -> float:
    """Exact McNemar p-value: a two-sided binomial test of the discordant pairs (`gained` succeeded only
    with the treatment, `lost` only without it)."""
    return float(binomtest(gained, gained + lost).pvalue) if gained + lost else 1.0


def _replay(episode: dict, paused: bool | None = None) -> tuple:
    """What two paired runs of an episode the layer never stopped share: its outcome and length, or, where
    the layer paused a release (which makes the episode longer), where the policy first let go."""
    if paused is None:
        paused = bool(episode.get("release_pauses"))  # results from before the pause have no count
    if paused:
        return (episode.get("first_let_go_step", episode["first_release_step"]),)
    return episode["success"], episode["steps"]


def paired_comparison(baseline: list[dict], treated: list[dict]) -> dict:
    """Episode by episode, two runs on the same seeds (made with `--paired_episodes`), e.g. without and
    with the layer: how many succeeded in both, only with the treatment, only without it, in neither;
    the exact McNemar p-value of the difference; and, as a check of the pairing, how many treated
    episodes saw no alarm and no fail-safe (`untouched`) and how many of those still ended differently,
    or, where a release pause made them longer, first let go on another step (0 when the pairing holds)."""
    by_seed = {e["seed"]: e for e in baseline}
    if sorted(by_seed) != sorted(e["seed"] for e in treated):
        raise ValueError("the two runs have different episode seeds: run both with the same --seed and "
                         "--eval.n_episodes")
    pairs = Counter((by_seed[e["seed"]]["success"], e["success"]) for e in treated)
    gained, lost = pairs[(False, True)], pairs[(True, False)]
    untouched = [e for e in treated if e["first_alarm_step"] is None and not e["fail_safe_steps"]]
    ended_differently = [e for e in untouched if _replay(e) != _replay(by_seed[e["seed"]], e.get("release_pauses"))]
    return {"n": len(treated), "both": pairs[(True, True)], "only_treated": gained, "only_baseline": lost,
            "neither": pairs[(False, False)], "mcnemar_p": mcnemar_p(gained, lost),
            "untouched": len(untouched), "untouched_differing": len(ended_differently)}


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


def layer_config(cfg: SafetyEvalPipelineConfig) -> SafetyLayerConfig:
    """The layer's config: the preset with the command line's overrides."""
    layer_cfg = resolve_preset(cfg.env.type, cfg.safety_preset, cfg.policy.type)
    layer_cfg.detection = cfg.safety
    if cfg.detection_stride is not None:
        layer_cfg = replace(layer_cfg, detection_stride=cfg.detection_stride)  # re-validates
    if cfg.hand_back_from_start is not None:
        layer_cfg = replace(layer_cfg, recovery=replace(layer_cfg.recovery, hand_back_from_start=cfg.hand_back_from_start))
    if cfg.er1_hold_s is not None:
        layer_cfg = replace(layer_cfg, recovery=replace(layer_cfg.recovery, er1_hold_s=cfg.er1_hold_s))
    if cfg.start_check is not None:
        layer_cfg = replace(layer_cfg, start_check=cfg.start_check)
    if cfg.release_check is not None:
        layer_cfg = replace(layer_cfg, release_check=cfg.release_check)
    if cfg.release_pause_s is not None:
        layer_cfg = replace(layer_cfg, release_pause_s=cfg.release_pause_s)  # re-validates
    return layer_cfg


def load_safety_artifacts(cfg: SafetyEvalPipelineConfig, layer_cfg: SafetyLayerConfig,
                          detector: AnomalyScorer | None = None) -> tuple[AnomalyScorer | None, SuccessModel | None]:
    """The detector (`detector` if given, else `--detector.path` at `--detector.threshold`) and the
    success model the layer needs; (None, None) with `--safety=false`."""
    if not cfg.safety:
        return None, None
    if detector is None:
        from safety_layer.detector import load_detector
        from safety_layer.detector.worker import DetectorProcess

        if cfg.detector.path is None:
            raise ValueError("--safety=true needs --detector.path=DIR (train one with safety-train-detector)")
        if cfg.detector.process:
            detector = DetectorProcess(cfg.detector.path, cfg.detector.threshold)
        else:
            detector = load_detector(cfg.detector.path)
            if cfg.detector.threshold is not None:
                detector.use_threshold(cfg.detector.threshold)
    if cfg.success_model.path is not None:
        return detector, SuccessModel.load(cfg.success_model.path)
    if layer_cfg.recovery.max_resets > 0:
        raise ValueError("--safety=true with ER3 needs --success_model.path=DIR (fit one with "
                         "safety-fit-success-model), or a preset with recovery.max_resets: 0")
    return detector, None


def eval_safety(cfg: SafetyEvalPipelineConfig, detector: AnomalyScorer | None = None) -> dict:
    """Runs the evaluation; `detector` overrides `--detector.path` with a scorer built in code."""
    output_dir = Path(cfg.output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    if cfg.anomalies is not None:
        if "anomalies" not in {f.name for f in fields(cfg.env)}:
            raise ValueError(f"--anomalies={cfg.anomalies} needs an env config with an `anomalies` field; "
                             f"env type {cfg.env.type!r} has none")
        cfg.env.anomalies = cfg.anomalies
    if cfg.eval.batch_size != 1:
        logging.warning("safety-eval runs episodes one at a time (the layer judges one env's frames); "
                        "eval.batch_size=%d is ignored", cfg.eval.batch_size)
    set_seed(cfg.seed)
    layer_cfg = layer_config(cfg)
    owns_detector = detector is None
    detector, success_model = load_safety_artifacts(cfg, layer_cfg, detector)
    envs = make_env(cfg.env, n_envs=1, use_async_envs=False, trust_remote_code=cfg.trust_remote_code)
    env = next(iter(next(iter(envs.values())).values()))
    max_steps = int(env.call("_max_episode_steps")[0])
    layer_cfg.max_episode_steps = max_steps

    policy = make_policy(cfg=cfg.policy, env_cfg=cfg.env, rename_map=cfg.rename_map)
    policy.eval()
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=cfg.policy, pretrained_path=cfg.policy.pretrained_path,
        preprocessor_overrides={"device_processor": {"device": str(policy.config.device)},
                                "rename_observations_processor": {"rename_map": cfg.rename_map}})
    env_preprocessor, env_postprocessor = make_env_pre_post_processors(env_cfg=cfg.env, policy_cfg=cfg.policy)

    layer = SafetyLayer.build(policy, preprocessor, postprocessor, layer_cfg, detector, success_model)
    action_names = [str(i) for i in range(layer_cfg.layout.action_dim)]

    episodes, video_paths = [], []
    start = time.perf_counter()
    for ep in trange(cfg.eval.n_episodes, desc="safety-eval episodes"):
        recorder = (EpisodeRecorder(output_dir / "rerun" / f"episode_{ep:03d}.rrd",
                                    [k for k in cfg.env.features_map.values() if "image" in k], action_names)
                    if cfg.rerun else None)
        frames = [] if cfg.videos and ep < cfg.max_videos else None
        if cfg.paired_episodes:
            set_seed(cfg.seed + ep)
        with torch.no_grad():
            metrics = run_episode(env, layer, env_preprocessor, env_postprocessor, cfg.seed + ep, max_steps,
                                  recorder, frames)
        if recorder is not None:
            recorder.close()
            metrics["rrd_path"] = str(recorder.path)
        if frames:
            path = output_dir / "videos" / f"eval_episode_{ep}.mp4"
            path.parent.mkdir(parents=True, exist_ok=True)
            write_video(str(path), np.stack(frames), fps=cfg.env.fps)
            video_paths.append(str(path))
        episodes.append({"episode_ix": ep, **metrics})
    eval_s = time.perf_counter() - start
    layer.close()
    if owns_detector and hasattr(detector, "close"):  # a DetectorProcess's worker
        detector.close()
    close_envs(envs)

    n = len(episodes)
    n_success = sum(e["success"] for e in episodes)
    info = {
        "overall": {
            "avg_sum_reward": float(np.mean([e["sum_reward"] for e in episodes])),
            "avg_max_reward": float(np.mean([e["max_reward"] for e in episodes])),
            "pc_success": 100.0 * n_success / n, "pc_success_ci95": [100.0 * b for b in wilson_interval(n_success, n)],
            "n_episodes": n, "eval_s": eval_s, "eval_ep_s": eval_s / n, "video_paths": video_paths,
        },
        "per_episode": episodes,
        "safety": {"enabled": cfg.safety, "anomalies": cfg.anomalies, "env_type": cfg.env.type,
                   "policy_type": cfg.policy.type, "paired_episodes": cfg.paired_episodes,
                   "layer_config": asdict(layer_cfg),
                   **safety_metrics(episodes, layer.monitor.ladder)},
    }
    (output_dir / "eval_info.json").write_text(json.dumps(info, indent=2))
    (output_dir / "tables.md").write_text(markdown_tables([info]))
    logging.info("pc_success %.1f%% over %d episodes -> %s", info["overall"]["pc_success"], n, output_dir)
    return info


@parser.wrap()
def parse_config(cfg: SafetyEvalPipelineConfig) -> SafetyEvalPipelineConfig:
    """Parses sys.argv the way lerobot-eval does (including `--policy.path`)."""
    return cfg


def check_policy_path(argv: list[str]) -> None:
    """Fails with the fix when `--policy.path` names a local path that holds no saved policy. Left to
    lerobot, a missing directory reads as an invalid Hub repo id, and a training run's directory as a
    bare missing config.json. A Hub id ("user/name", which does not exist locally) is left to lerobot."""
    values = [arg.split("=", 1)[1] for arg in argv if arg.startswith("--policy.path=")]
    if not values:
        return
    raw = values[-1]
    path = Path(raw).expanduser()
    if (path / "config.json").is_file():
        return
    if path.is_dir():
        last = path / "checkpoints" / "last" / "pretrained_model"
        saved = [last] if (last / "config.json").is_file() else [
            config.parent for config in sorted(path.glob("**/pretrained_model/config.json"))]
        hint = (f"; a training run keeps it under checkpoints/, e.g. --policy.path={saved[-1]}" if saved
                else "; pass a `pretrained_model` directory written by lerobot-train")
        raise SystemExit(f"--policy.path={path}: no config.json in this directory{hint}")
    if raw.startswith(("/", ".", "~")) or raw.count("/") != 1:
        raise SystemExit(f"--policy.path={path}: no such directory (and not a Hub repo id `user/name`)")


def main() -> None:
    logging.basicConfig(level=logging.INFO)
    register_third_party_plugins()
    check_policy_path(sys.argv[1:])
    eval_safety(parse_config())


if __name__ == "__main__":
    main()
