"""`safety-train-detector`: train the visual anomaly detector from LeRobot datasets and write its artifact.

    uv run safety-train-detector --dataset.repo_id=local/bowl_nominal --dataset.root=datasets/bowl_nominal \
        --val.repo_id=local/bowl_val --val.root=datasets/bowl_val --output_dir=outputs/detector \
        [--config_path=safety_layer/configs/detector/cpu-small.yaml] \
        [--camera_keys='[observation.images.wrist,observation.images.scene]']   # one detector per camera
        [--motion.camera_key=observation.images.scene]    # + a temporal member on the fixed camera
        [--sharpness.camera_key=observation.images.wrist]  # + a blur check on the wrist camera
"""

import dataclasses
from pathlib import Path

import draccus

from safety_layer.detector.report import write_report
from safety_layer.detector.train import TrainDetectorConfig, train_detector, train_multi_camera


def run(cfg: TrainDetectorConfig) -> Path:
    out = Path(cfg.output_dir)
    config = dataclasses.asdict(cfg)
    for option, member in (("motion", "a temporal member"), ("sharpness", "a sharpness member")):
        if getattr(cfg, option).camera_key is not None and not cfg.camera_keys:
            raise ValueError(f"{member} (--{option}.camera_key) is judged beside frame detectors: give "
                             "--camera_keys='[...]' with that camera among them")
    if cfg.camera_keys:
        det, report, member_reports = train_multi_camera(cfg)
    else:
        (det, report), member_reports = train_detector(cfg), {}
    det.extra["train_config"] = config
    det.save_pretrained(out)
    for key, member_report in member_reports.items():
        member_config = {**config, "camera_key": member_report["camera_key"], "camera_keys": None}
        write_report(member_report, out / report["members"][key], member_config)
    write_report(report, out, config)
    return out


@draccus.wrap()
def main(cfg: TrainDetectorConfig) -> None:
    out = run(cfg)
    metrics = (out / "report.md").read_text()
    print(metrics)
    print(f"detector written to {out}")


if __name__ == "__main__":
    main()
