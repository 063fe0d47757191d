"""`safety-train-detector`: train the visual anomaly detector from LeRobot datasets and write its artifact.

    uv run safety-train-detector --dataset.repo_id=local/bowl_nominal --dataset.root=datasets/bowl_nominal \
        --val.repo_id=local/bowl_val --val.root=datasets/bowl_val --output_dir=outputs/detector \
        [--config_path=safety_layer/configs/detector/cpu-small.yaml] \
        [--camera_keys='[observation.images.wrist,observation.images.scene]']   # one detector per camera
        [--motion.camera_key=observation.images.scene]    # + a temporal member on the fixed camera
        [--sharpness.camera_key=observation.images.wrist]  # + a blur check on the wrist camera
"""

from pathlib import Path

import draccus

from safety_layer.cli.input_errors import one_line_input_errors
from safety_layer.detector.train import check_inputs, save_training, train
from safety_layer.detector.train_config import TrainDetectorConfig


def run(cfg: TrainDetectorConfig) -> Path:
    return save_training(train(cfg), cfg)


@draccus.wrap()
def _main(cfg: TrainDetectorConfig) -> None:
    try:
        check_inputs(cfg)  # a bad flag fails in a line, before any dataset is decoded
    except (ValueError, FileNotFoundError) as err:
        raise SystemExit(f"safety-train-detector: {err}") from None
    out = run(cfg)
    print((out / "report.md").read_text())
    print(f"detector written to {out}")


def main() -> None:
    with one_line_input_errors("safety-train-detector"):
        _main()


if __name__ == "__main__":
    main()
