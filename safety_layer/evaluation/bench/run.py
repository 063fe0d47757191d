"""run_bench: a protocol's shards on a worker pool, after every check that can fail has passed.

Before any episode runs: the protocol and the selection (names, splits, the test-seed overlap rule),
the layer config of every cell, each suite's env (an unknown anomaly suite fails as the env is built),
the checkpoint's input features against the env's, and the detector and success-model artifacts.
"""

import copy
import logging
import time
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from lerobot.envs.factory import make_env
from lerobot.envs.utils import close_envs, env_to_policy_features
from tqdm import tqdm

from safety_layer.evaluation.bench.pool import BenchPool, CellRun
from safety_layer.evaluation.bench.protocol import BenchProtocol, ConditionSpec, ProtocolError, SuiteSpec
from safety_layer.evaluation.bench.scorers import SCORERS, AlarmProcess
from safety_layer.evaluation.bench.shards import episode_range, read_units, shard_ids, write_unit
from safety_layer.evaluation.config import SafetyEvalPipelineConfig
from safety_layer.evaluation.runner import layer_config, load_safety_artifacts

# The layer overrides each kind adds to the run's preset (docs/decisions/0024-benchmark-protocol.md).
KIND_OVERRIDES = {"no_layer": ["--gripper.enabled=false", "--envelope.enabled=false"]}
LAYER_KINDS = ("detector", "oracle", "blind")


@dataclass
class BenchPlan:
    protocol: BenchProtocol
    split: str
    cells: list[tuple[SuiteSpec, list[ConditionSpec]]]
    # What every shard file of this run must share: the protocol file's hash, the split, the cells.
    identity: dict


def cell_config(base: SafetyEvalPipelineConfig, plan: BenchPlan, suite: SuiteSpec,
                condition: ConditionSpec, out: Path) -> SafetyEvalPipelineConfig:
    """The safety-eval config of one suite x condition: episode i from seed split.start + i."""
    cfg = copy.deepcopy(base)
    if suite.anomalies is not None:
        if "anomalies" not in {f.name for f in fields(cfg.env)}:
            raise ProtocolError(f"suite {suite.name!r} needs an env config with an `anomalies` field; env type "
                                f"{cfg.env.type!r} has none")
        cfg.env.anomalies = suite.anomalies
    cfg.anomalies = suite.anomalies
    cfg.safety = condition.kind in LAYER_KINDS
    cfg.layer.overrides = [*base.layer.overrides, *KIND_OVERRIDES.get(condition.kind, []), *condition.layer_overrides]
    cfg.seed = getattr(plan.protocol.seeds, plan.split).start
    cfg.eval.n_episodes = plan.protocol.suite_episodes(suite)
    cfg.output_dir = out / "episodes" / suite.name / condition.name
    cfg.rerun, cfg.videos, cfg.workers = False, False, 1
    return cfg


def _cell_runs(base, plan: BenchPlan, out: Path) -> dict[tuple[str, str], CellRun]:
    return {(s.name, c.name): CellRun((s.name, c.name), cell_config(base, plan, s, c, out),
                                      c.kind if c.kind in SCORERS else None)
            for s, conditions in plan.cells for c in conditions}


def check_features(cfg: SafetyEvalPipelineConfig) -> None:
    """The checkpoint's input features must be ones the env gives, with the same shapes."""
    env_features = env_to_policy_features(cfg.env)
    for key, feature in (cfg.policy.input_features or {}).items():
        if key not in env_features:
            raise ProtocolError(f"--policy.path={cfg.policy.pretrained_path}: the checkpoint takes {key}, which env "
                                f"type {cfg.env.type!r} does not give (it gives {sorted(env_features)}); "
                                "pass the env flags it was trained with (e.g. --env.image_size)")
        if tuple(env_features[key].shape) != tuple(feature.shape):
            raise ProtocolError(f"--policy.path={cfg.policy.pretrained_path}: {key} has shape {tuple(feature.shape)} "
                                f"in the checkpoint and {tuple(env_features[key].shape)} in env type "
                                f"{cfg.env.type!r}; pass the env flags it was trained with (e.g. --env.image_size)")


def preflight(runs: dict[tuple[str, str], CellRun]) -> float:
    """Every check of the module docstring; returns the control rate (fps) of the layer's layout."""
    layer_cfgs = {key: layer_config(cell.cfg) for key, cell in runs.items()}  # a bad --layer.* override fails here
    first_of_suite: dict[str, CellRun] = {}
    for (suite, _), cell in runs.items():
        first_of_suite.setdefault(suite, cell)
    for cell in first_of_suite.values():  # an unknown anomaly suite fails as its env is built
        close_envs(make_env(cell.cfg.env, n_envs=1, use_async_envs=False))
    check_features(next(iter(runs.values())).cfg)
    checked = set()
    for key, cell in runs.items():
        if cell.cfg.safety and cell.scorer not in checked:
            checked.add(cell.scorer)
            probe = copy.deepcopy(cell.cfg)
            probe.detector.process = False
            detector, _ = load_safety_artifacts(probe, layer_cfgs[key], SCORERS[cell.scorer]() if cell.scorer else None)
            detector.threshold  # noqa: B018 - raises the loader's ArtifactError, naming the file and field
    return next(iter(layer_cfgs.values())).layout.fps


def run_shards(base: SafetyEvalPipelineConfig, plan: BenchPlan, out: Path, workers: int,
               shard: tuple[int, int]) -> dict:
    """Runs this machine's units (suite x condition x shard) that are not finished under `out`; returns
    {"ran": [...], "skipped": [...], "fps": ...}. Cell by cell, so a worker keeps building few conditions;
    the blind conditions after the detector ones whose alarms they copy."""
    runs = _cell_runs(base, plan, out)
    fps = preflight(runs)
    done = read_units(out, plan.identity)
    protocol = plan.protocol
    mine = [(k, s, c) for s, conditions in plan.cells for c in conditions for k in shard_ids(protocol, *shard)
            if len(episode_range(protocol, k, protocol.suite_episodes(s)))]
    todo = [u for u in mine if (u[0], u[1].name, u[2].name) not in done]
    skipped = [(k, s.name, c.name) for k, s, c in mine if (k, s.name, c.name) in done]
    logging.info("safety-bench: %d units to run, %d already finished under %s", len(todo), len(skipped), out)
    total = sum(len(episode_range(protocol, k, protocol.suite_episodes(s))) for k, s, _ in todo)
    start = time.perf_counter()
    if todo:
        pool = BenchPool(workers)
        try:
            with tqdm(total=total, desc=f"safety-bench episodes ({workers} workers)") as bar:
                for wave in (False, True):
                    _run_units(pool, plan, runs, [u for u in todo if (u[2].rate_from is not None) == wave],
                               done, out, bar)
        except BaseException:
            pool.close(cancel=True)
            raise
        pool.close()
    # Wall time from the pool's start to its last episode: workers' start-up and builds included.
    return {"ran": [(k, s.name, c.name) for k, s, c in todo], "skipped": skipped, "fps": fps,
            "episodes": total, "episodes_wall_s": time.perf_counter() - start}


def _run_units(pool: BenchPool, plan: BenchPlan, runs: dict, units: list, done: dict, out: Path,
               bar: tqdm) -> None:
    """Submits every episode of `units` and writes each unit as soon as its last episode ends."""
    protocol, pending, futures = plan.protocol, {}, {}

    def finish(future) -> None:
        unit, ep = futures.pop(future)
        pending[unit][ep] = future.result()[1]
        bar.update()
        if len(pending[unit]) == len(episode_range(protocol, unit[0], protocol.suite_episodes(protocol.suite(unit[1])))):
            done[unit] = [pending[unit][e] for e in sorted(pending[unit])]
            write_unit(out, *unit, plan.identity, done[unit])

    for k, suite, condition in units:
        unit = (k, suite.name, condition.name)
        pending[unit] = {}
        copied = done[(k, suite.name, condition.rate_from)] if condition.rate_from is not None else None
        for i, ep in enumerate(episode_range(protocol, k, protocol.suite_episodes(suite))):
            params = asdict(AlarmProcess.of_episode(copied[i])) if copied is not None else {}
            future = pool.submit(runs[(suite.name, condition.name)], ep, params)
            futures[future] = unit, ep
            if future.done():  # run in this process: write its unit before the next episode starts
                finish(future)
    for future in as_completed(list(futures)):
        finish(future)
