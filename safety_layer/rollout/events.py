"""What the operator and the dataset learn of the guard: a JSON-lines event log, and, with a recording
strategy, the episode the event happened in (docs/decisions/0026-rollout-integration.md)."""

import json
import logging
import time
from pathlib import Path

from lerobot.datasets import LeRobotDataset

from safety_layer.step_record import StepRecord

logger = logging.getLogger(__name__)

EVENTS_FILENAME = "safety_events.jsonl"


class SafetyEventLog:
    """A `GuardListener` that appends each event to `path`; with `dataset`, each line names the episode
    being recorded (its index in the dataset) and the frame, so a reviewer finds it in the data. Its
    default place is the dataset's `meta/` folder."""

    def __init__(self, path: Path | None, dataset: LeRobotDataset | None = None):
        if path is None:
            if dataset is None:
                raise ValueError("SafetyEventLog needs a path or a dataset to write meta/safety_events.jsonl in")
            path = Path(dataset.root) / "meta" / EVENTS_FILENAME
        self.path, self.dataset = Path(path), dataset
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.events: list[dict] = []

    def step(self, record: StepRecord) -> None:
        pass  # only events are logged here; every step goes to Rerun

    def event(self, text: str, record: StepRecord | None) -> None:
        entry = {"time": time.time(), "event": text}
        if record is not None:
            entry |= {"stage": record.stage.name, "score": record.score, "threshold": record.threshold,
                      "executed_action": record.executed_action}
        if self.dataset is not None:
            buffer = self.dataset.episode_buffer or {}
            entry |= {"episode_index": self.dataset.num_episodes, "frame_index": int(buffer.get("size", 0))}
        logger.warning("safety: %s", text)
        self.events.append(entry)
        with self.path.open("a") as file:
            file.write(json.dumps(entry, allow_nan=True) + "\n")
