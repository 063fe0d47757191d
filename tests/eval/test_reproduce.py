"""eval/reproduce.sh: its syntax, and in a dry run every command it prints parses with the flags it
gives, by the command's own parser (checkpoints it would train stand in as tiny saved configs)."""

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from eval_kit import EVAL

pytest.importorskip("lerobot_env_bowl")
REPO = EVAL.parent
SCRIPT = EVAL / "reproduce.sh"
SEEDS = ("200000", "300000", "400000")
CONDITIONS = ("nominal", "paper_without", "paper_with", "nominal_with")


def test_reproduce_sh_is_valid_bash():
    subprocess.run(["bash", "-n", str(SCRIPT)], check=True)


def dry_run(out: Path, *runs: str) -> list[list[str]]:
    env = {**os.environ, "DRY_RUN": "1", "OUT": str(out)}
    text = subprocess.run(["bash", str(SCRIPT), *runs], env=env, capture_output=True, text=True, check=True).stdout
    return [shlex.split(line) for line in text.splitlines()]


def test_an_unknown_run_is_refused(tmp_path):
    done = subprocess.run(["bash", str(SCRIPT), "diffusion"], env={**os.environ, "DRY_RUN": "1", "OUT": str(tmp_path)},
                          capture_output=True, text=True)
    assert done.returncode == 2 and "octo, act_queue or act_every_step" in done.stderr


def act_config(directory: Path) -> None:
    from lerobot.configs import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig

    ACTConfig(input_features={"observation.images.wrist": PolicyFeature(FeatureType.VISUAL, (3, 128, 128)),
                              "observation.state": PolicyFeature(FeatureType.STATE, (14,))},
              output_features={"action": PolicyFeature(FeatureType.ACTION, (7,))}, device="cpu").save_pretrained(directory)


def lerobot_parse(config_class, argv: list[str]):
    """`argv` parsed as a lerobot command (`parser.wrap`, which reads sys.argv) parses it into `config_class`."""
    from lerobot.configs import parser

    def command(cfg: config_class):  # noqa: ANN202 - parser.wrap reads the annotation
        return cfg

    command.__annotations__ = {"cfg": config_class}
    saved, sys.argv = sys.argv, ["command", *argv]
    try:
        return parser.wrap()(command)()
    finally:
        sys.argv = saved


def test_every_command_of_the_dry_run_parses(octo_checkpoint, tmp_path, monkeypatch):
    import draccus
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.utils.import_utils import register_third_party_plugins
    from lerobot_env_bowl.record import RecordConfig

    from safety_layer.cli import eval as eval_cli
    from safety_layer.cli import fit_success_model
    from safety_layer.detector.train_config import TrainDetectorConfig
    from safety_layer.evaluation.preset import resolve_preset

    register_third_party_plugins()
    monkeypatch.chdir(REPO)  # the script's paths are relative to the repo root, as it runs there
    out = tmp_path / "out"
    shutil.copytree(octo_checkpoint, out / "train/octo-cpu-small/checkpoints/010000/pretrained_model")
    act_config(out / "train/act-cpu-small/checkpoints/001000/pretrained_model")

    commands = dry_run(out)
    assert all(argv[:2] == ["uv", "run"] for argv in commands)
    seen: dict[str, list] = {}
    for argv in commands:
        name, args = argv[2], argv[3:]
        if name == "safety-eval":
            cfg = eval_cli.parse_config(args)
            layer = resolve_preset(cfg.env.type, cfg.layer.preset, cfg.policy.type, cfg.layer.overrides)
            seen.setdefault(name, []).append((cfg, layer))
        elif name == "safety-train-detector":
            seen.setdefault(name, []).append(draccus.parse(TrainDetectorConfig, args=args))
        elif name == "safety-fit-success-model":
            seen.setdefault(name, []).append(fit_success_model.parse_config(args))
        elif name == "bowl-record":
            seen.setdefault(name, []).append(lerobot_parse(RecordConfig, args))
        elif name == "lerobot-train":
            seen.setdefault(name, []).append(lerobot_parse(TrainPipelineConfig, args))
        else:
            assert argv[2:4] == ["python", "eval/pooled_table.py"], argv
            seen.setdefault("pooled_table", []).append(Path(argv[4]))
    # Three expert datasets and one set of rollouts per policy; octo and ACT trained once each.
    assert len(seen["bowl-record"]) == 5 and [c.policy.type for c in seen["lerobot-train"]] == ["octo", "act"]
    assert len(seen["safety-fit-success-model"]) == len(seen["safety-train-detector"]) == 2
    assert all(c.combination == "rank_ratio" and c.sharpness.camera_key and c.motion.state_key
               for c in seen["safety-train-detector"])  # the recommended detector
    assert [p.name for p in seen["pooled_table"]] == ["octo", "act_queue", "act_every_step"]

    runs = {}
    for cfg, layer in seen["safety-eval"]:
        run, seed, condition = Path(cfg.output_dir).relative_to(out).parts
        runs.setdefault(run, set()).add((seed, condition))
        assert cfg.eval.n_episodes == 50 and cfg.seed == int(seed.removeprefix("seed_"))
        assert cfg.safety == condition.endswith("_with") and (cfg.anomalies == "paper") == condition.startswith("paper")
        # The reported tables were measured with the ladder resuming after giving up.
        assert layer.recovery.resume_after_give_up or not cfg.safety
        if run == "octo":  # octo's preset, and the layer hands back from the start pose
            assert layer.detection_stride == 2 and layer.recovery.hand_back_from_start == cfg.safety
        else:
            assert cfg.env.target_colour == "blue" and layer.detection_stride == 1
            assert (cfg.policy.n_action_steps == 1) == (run == "act_every_step")
    assert runs == {run: {(f"seed_{s}", c) for s in SEEDS for c in CONDITIONS}
                    for run in ("octo", "act_queue", "act_every_step")}
