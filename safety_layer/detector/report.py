"""The training report beside the artifact: report.json, report.md, a PR curve and a score histogram."""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sklearn.metrics import precision_recall_curve

from safety_layer.detector.data import FrameSet


@dataclass
class TrainingReport:
    """What one training of a member or of a multi-camera detector measured. `to_json` gives report.json;
    `scores` (each split's float64 scores) are summarised there and drawn in the plots. A member's report
    has a `roi`; a multi-camera detector's has `members`, `normalizers` and `combination`."""

    splits: dict
    test_source: str
    camera_key: str
    frame_hw: list[int]
    metrics: dict
    scores: dict[str, np.ndarray | None]
    timings: dict
    roi: list[float] | None = None
    dino: dict | None = None  # the DINO fine-tuning's losses and sizes, when the member was fine-tuned
    motion: dict | None = None  # a temporal member's lag and state conditioning
    score_unit: str | None = None  # what the score measures, when it is not a frame member's kNN distance
    without_finetuning: dict | None = None  # the metrics of the same member without DINO fine-tuning
    without_finetuning_scores: dict[str, np.ndarray | None] | None = None
    members: dict[str, str] | None = None  # member name -> its subdirectory
    normalizers: dict[str, float] | None = None
    combination: str | None = None

    @property
    def is_ensemble(self) -> bool:
        return self.members is not None

    def to_json(self, config: dict) -> dict:
        """report.json's content: the fields that are not None (a member's `roi` always), a summary of the
        scores, and the training's `config`."""
        fields = {"splits": self.splits, "without_finetuning": self.without_finetuning, "dino": self.dino,
                  "test_source": self.test_source, "camera_key": self.camera_key, "frame_hw": self.frame_hw,
                  "members": self.members, "normalizers": self.normalizers, "combination": self.combination,
                  "motion": self.motion, "score_unit": self.score_unit, "metrics": self.metrics,
                  "timings": self.timings}
        out = {k: v for k, v in fields.items() if v is not None}
        if not self.is_ensemble:
            out["roi"] = self.roi
        out["score_summary"] = {
            k: {"n": len(v), "mean": float(np.mean(v)), "p50": float(np.median(v)), "p99": float(np.quantile(v, 0.99))}
            for k, v in self.scores.items() if v is not None}
        out["config"] = config
        return out


def _plots(report: dict, scores: dict, val_test: FrameSet | None, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    threshold = report["metrics"]["threshold"]["value"]
    if val_test is not None and val_test.anomaly.any() and (~val_test.anomaly).any():
        precision, recall, _ = precision_recall_curve(val_test.anomaly, scores["val_test"])
        fig, ax = plt.subplots(figsize=(5, 4))
        ax.plot(recall, precision, label=_variant_name(report))
        op = report["metrics"]["test_frames"]
        ax.scatter([op["recall"]], [op["precision"]], color="red", zorder=3, label=f"threshold {threshold:.3g}")
        ax.set(xlabel="recall", ylabel="precision", title="PR curve, held-out validation frames", xlim=(0, 1.02), ylim=(0, 1.02))
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "pr_curve.png", dpi=120)
        plt.close(fig)
        written.append("pr_curve.png")
    fig, ax = plt.subplots(figsize=(6, 4))
    groups = []
    if scores.get("calibration") is not None:
        groups.append(("nominal calibration", scores["calibration"]))
    if val_test is not None:
        groups += [("val nominal", scores["val_test"][~val_test.anomaly]), ("val anomalous", scores["val_test"][val_test.anomaly])]
    groups = [(name, s) for name, s in groups if len(s)]
    bins = np.histogram_bin_edges(np.concatenate([s for _, s in groups]), bins=50)
    for name, s in groups:
        ax.hist(s, bins=bins, alpha=0.5, density=True, label=f"{name} ({len(s)})")
    ax.axvline(threshold, color="red", linestyle="--", label="threshold")
    ax.set(xlabel=report.get("score_unit", "anomaly score (kNN distance, z-scored features)"), ylabel="density",
           title="score histogram")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "score_histogram.png", dpi=120)
    plt.close(fig)
    written.append("score_histogram.png")
    return written


def _variant_name(report: dict) -> str:
    return "fine-tuned" if "dino" in report or "without_finetuning" in report else "detector"


def _fmt(x) -> str:
    return f"{x:.3f}" if isinstance(x, float) else str(x)


def _table(rows: dict, columns: list[str]) -> list[str]:
    lines = ["| | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for name, row in rows.items():
        lines.append(f"| {name} | " + " | ".join(_fmt(row.get(c, "")) for c in columns) + " |")
    return lines


def write_report(training: TrainingReport, out: Path, config: dict, val_test: FrameSet | None) -> None:
    """Writes report.json, report.md and the plots into `out`; `val_test`: the labelled held-out frames
    the metrics come from (for the PR curve), or None."""
    out = Path(out)
    report = training.to_json(config)
    plots = _plots(report, training.scores, val_test, out)
    (out / "report.json").write_text(json.dumps(report, indent=2, default=float))

    metrics, timings = report["metrics"], report["timings"]
    thr = metrics["threshold"]
    lines = [
        "# Anomaly detector report", "",
        f"Camera `{report['camera_key']}`, frames {report['frame_hw'][0]}x{report['frame_hw'][1]}"
        + (f" (region of interest {report['roi']}: top, left, bottom, right)" if report.get("roi") else "") + "; "
        f"threshold **{thr['value']:.4g}** by `{thr['method']}` {thr['params']} (anomalous iff score >= threshold).",
        "",
    ]
    if "members" in report:
        unit = {"rank_ratio": "ranked among its own calibration scores below its normalizer (in [0, 1)) and divided "
                              "by it from there on"}.get(report.get("combination"), "divided by its normalizer")
        lines += [f"Members judged together (`{report.get('combination', 'max_ratio')}`: anomalous iff any member's "
                  f"score, {unit}, reaches the threshold); each member's own report is in its directory:", ""]
        lines += [f"- `{key}`: [{sub}/report.md]({sub}/report.md), normalizer {report['normalizers'][key]:.4g}"
                  for key, sub in report["members"].items()]
        lines += [""]
    lines += ["## Held-out metrics"]
    columns_frames = ["n_frames", "n_anomalous", "precision", "recall", "f1", "auroc", "average_precision",
                      "false_positive_rate"]
    columns_roll = ["n_anomalous_rollouts", "n_nominal_rollouts", "tpr", "tnr", "median_delay_frames"]
    variants = {_variant_name(report): metrics}
    if "without_finetuning" in report:
        variants["without fine-tuning"] = report["without_finetuning"]
    if any("test_frames" in v for v in variants.values()):
        lines += ["", f"Frames of the {report['test_source']}:", ""]
        lines += _table({k: v["test_frames"] for k, v in variants.items() if "test_frames" in v}, columns_frames)
        lines += ["", "Rollouts (alarm = debounced, "
                  f"{config['threshold']['debounce_n']}-of-{config['threshold']['debounce_m']}); "
                  "TNR also on held-out nominal calibration rollouts:", ""]
        rows = {}
        for k, v in variants.items():
            if "test_rollouts" in v:
                rows[f"{k}: held-out test"] = v["test_rollouts"]
            if "calibration_rollouts" in v:
                rows[f"{k}: nominal calibration"] = v["calibration_rollouts"]
        lines += _table(rows, columns_roll)
        lines += ["", "## By anomaly type (held-out frames, fine-tuned detector)", ""]
        lines += _table(metrics["test_by_type"], ["n_frames", "recall", "auroc_vs_nominal", "median_score",
                                                  "false_positive_rate"])
    if "calibration_frames" in metrics:
        lines += ["", f"Nominal calibration frames: {metrics['calibration_frames']['n_frames']}, "
                  f"false-alarm rate at the threshold {metrics['calibration_frames']['false_alarm_rate']:.4f}."]
    lines += ["", "Threshold candidates:", ""]
    for name, cand in metrics["candidates"].items():
        lines.append(f"- `{name}`: {cand['value']:.4g} {cand['params']} {cand['stats']}")
    if "start_check" in metrics:
        start = metrics["start_check"]
        lines += ["", f"Start check (the `start` candidate, judged on each episode's first frame): false-alarm rate "
                  f"{start['calibration_false_alarm_rate']:.3f} on {start['calibration_episodes']} calibration episodes"
                  + ("." if "test_first_frames" not in start else "; on the test episodes' first frames:"), ""]
        if "test_first_frames" in start:
            lines += _table({"first frames": start["test_first_frames"]},
                            ["n_frames", "n_anomalous", "precision", "recall", "false_positive_rate"])
    if "test_by_candidate" in metrics:
        lines += ["", "Every candidate on the held-out frames (TNR on the nominal calibration rollouts):", ""]
        rows = {}
        for name, c in metrics["test_by_candidate"].items():
            nominal_tnr = c["nominal_rollouts"]["tnr"] if c["nominal_rollouts"] else float("nan")
            rows[name] = {"threshold": float(c["threshold"]), **c["frames"], "rollout_tpr": c["rollouts"]["tpr"],
                          "nominal_rollout_tnr": nominal_tnr,
                          "median_delay_frames": c["rollouts"]["median_delay_frames"]}
        lines += _table(rows, ["threshold", "precision", "recall", "f1", "false_positive_rate", "rollout_tpr",
                               "nominal_rollout_tnr", "median_delay_frames"])
    if "dino" in report:
        losses = report["dino"]["epoch_losses"]
        lines += ["", f"DINO: {report['dino']['steps']} steps on {report['dino']['frames']} frames, "
                  f"loss {losses[0]:.3f} -> {losses[-1]:.3f} (per-epoch means: {', '.join(f'{x:.3f}' for x in losses)})."]
    lines += ["", "## Timings", ""] + [f"- {k}: {_fmt(float(v))}" for k, v in timings.items()]
    lines += ["", "Plots: " + ", ".join(f"[{p}]({p})" for p in plots), ""]
    (out / "report.md").write_text("\n".join(lines))
