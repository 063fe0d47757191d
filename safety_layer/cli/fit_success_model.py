"""Fit the ER3 success model from a LeRobot dataset's start states and episode outcomes.

    uv run safety-fit-success-model --config_path=fit_success_model_bowl \
        --dataset.repo_id=local/bowl_policy_nominal --dataset.root=datasets/bowl_policy_nominal \
        --output_dir=outputs/success_model

`--config_path` takes a YAML path or the name of a shipped safety preset (fit_success_model_bowl).
"""

import json
import logging
import sys
from dataclasses import dataclass, field
from pathlib import Path

import draccus

from safety_layer.cli.input_errors import one_line_input_errors
from safety_layer.configs import resolve_preset_path
from safety_layer.recovery.success_model import SuccessModel


@dataclass
class LocalDatasetConfig:
    repo_id: str = "local/dataset"
    root: Path | None = None


@dataclass
class FitSuccessModelConfig:
    dataset: LocalDatasetConfig = field(default_factory=LocalDatasetConfig)
    output_dir: Path = Path("outputs/success_model")
    # Indices of the end-effector position in observation.state (the bowl env: [0, 1, 2]).
    ee_pos_state_indices: list[int] = field(default_factory=list)
    max_components: int = 6
    seed: int = 0
    state_key: str = "observation.state"
    success_key: str = "next.success"
    # Count every episode as successful and read no outcome column: for teleoperated demos recorded with
    # lerobot-record (which writes no `next.success`) where only successful episodes were kept.
    all_episodes_successful: bool = False


def check_inputs(cfg: FitSuccessModelConfig) -> None:
    """Raises ValueError naming the flag, before the dataset is read."""
    if cfg.dataset.root is None:
        raise ValueError("--dataset.root=PATH is required (a local LeRobotDataset)")
    if not cfg.ee_pos_state_indices:
        raise ValueError("--ee_pos_state_indices is required, e.g. '[0,1,2]', or pass "
                         "--config_path=fit_success_model_bowl")
    if cfg.max_components < 1:
        raise ValueError(f"--max_components={cfg.max_components}: the GMM needs at least 1 component")


def fit(cfg: FitSuccessModelConfig) -> Path:
    check_inputs(cfg)
    model = SuccessModel.from_dataset(cfg.dataset.repo_id, cfg.dataset.root, cfg.ee_pos_state_indices,
                                      max_components=cfg.max_components, seed=cfg.seed,
                                      state_key=cfg.state_key,
                                      success_key=None if cfg.all_episodes_successful else cfg.success_key)
    path = model.save(cfg.output_dir)
    logging.info("success model: %d components from %d/%d successful episodes -> %s\nBIC per k: %s",
                 model.n_components, model.metadata["n_successful"], model.metadata["n_episodes"], path,
                 json.dumps(model.metadata["bic"]))
    return path


def _shipped_config_path(arg: str) -> str:
    """`--config_path=NAME` of a shipped safety preset -> its path; any other argument as it is."""
    if not arg.startswith("--config_path="):
        return arg
    return f"--config_path={resolve_preset_path('safety', arg.split('=', 1)[1])}"


def parse_config(argv: list[str] | None = None) -> FitSuccessModelConfig:
    argv = sys.argv[1:] if argv is None else argv
    return draccus.parse(FitSuccessModelConfig, args=[_shipped_config_path(arg) for arg in argv])


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    with one_line_input_errors("safety-fit-success-model"):
        cfg = parse_config()
    try:
        fit(cfg)
    except ValueError as err:  # bad flags or a dataset without the needed columns: one line, not a traceback
        raise SystemExit(f"safety-fit-success-model: error: {err}") from None


if __name__ == "__main__":
    main()
