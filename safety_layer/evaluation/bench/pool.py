"""The bench's worker processes (or this process, with one worker): each builds a cell's `Condition` (env, policy, layer, scorer) at its
first episode of that cell and keeps the last few, so the episodes of a cell, submitted together,
reuse them. An episode's result depends only on its cell and its index (paired seeding,
docs/decisions/0010-paired-episodes.md), never on the worker that ran it (docs/decisions/0021-parallel-episodes.md)."""

import multiprocessing
from collections import OrderedDict
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing.util import Finalize

import torch
from lerobot.utils.import_utils import register_third_party_plugins

from safety_layer.evaluation.bench.scorers import SCORERS
from safety_layer.evaluation.config import SafetyEvalPipelineConfig
from safety_layer.evaluation.runner import Condition

# Conditions a worker keeps: one per cell it ran last (each holds an env, a policy and a detector).
KEPT = 2
# (condition, its finalizer: closes it once, at eviction or as the worker exits)
_conditions: "OrderedDict[tuple[str, str], tuple[Condition, Finalize]]" = OrderedDict()


@dataclass(frozen=True)
class CellRun:
    """What a worker needs to run a cell's episodes: its key (suite, condition), its config, and the
    baseline scorer it uses in place of --detector.path ("oracle", "blind"; None: the config's)."""

    key: tuple[str, str]
    cfg: SafetyEvalPipelineConfig
    scorer: str | None


def _init_worker() -> None:
    torch.set_num_threads(1)  # N workers share the cores
    register_third_party_plugins()


def _condition(cell: CellRun) -> Condition:
    if cell.key in _conditions:
        _conditions.move_to_end(cell.key)
        return _conditions[cell.key][0]
    while len(_conditions) >= KEPT:
        _conditions.popitem(last=False)[1][1]()
    scorer = SCORERS[cell.scorer]() if cell.scorer else None
    condition = Condition(cell.cfg, scorer, feed=scorer)
    _conditions[cell.key] = condition, Finalize(condition, condition.close, exitpriority=0)
    return condition


def run_episode(cell: CellRun, ep: int, params: dict) -> tuple[tuple[str, str], dict]:
    return cell.key, _condition(cell).run(ep, params).metrics


class BenchPool:
    """A forkserver pool (as safety-eval's, docs/decisions/0021-parallel-episodes.md) of `workers`
    processes; with one worker, the episodes run in this process as they are submitted (as safety-eval
    runs them), which spares the workers' start-up."""

    def __init__(self, workers: int):
        self.executor = None
        if workers > 1:
            context = multiprocessing.get_context("forkserver")
            context.set_forkserver_preload([__name__])
            self.executor = ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker)

    def submit(self, cell: CellRun, ep: int, params: dict) -> Future:
        if self.executor is not None:
            return self.executor.submit(run_episode, cell, ep, params)
        future = Future()
        future.set_result(run_episode(cell, ep, params))  # an error propagates at once
        return future

    def close(self, cancel: bool = False) -> None:
        if self.executor is not None:
            self.executor.shutdown(wait=not cancel, cancel_futures=cancel)
            return
        while _conditions:  # this process's conditions: their envs and detectors
            _conditions.popitem()[1][1]()
