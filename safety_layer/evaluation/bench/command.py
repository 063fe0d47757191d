"""The run and merge commands behind `safety-bench` (docs/decisions/0024-benchmark-protocol.md).

OUT/run.json holds what the report cites: the protocol file and its sha256, the split, the commit, the
exact command (one per machine after a merge) and the layer's control rate.
"""

import json
import logging
import os
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from safety_layer.evaluation.bench.protocol import ProtocolError, file_sha256, load_protocol, select
from safety_layer.evaluation.bench.report import write_report
from safety_layer.evaluation.bench.run import BenchPlan, run_shards
from safety_layer.evaluation.bench.seeds import check_test_seeds
from safety_layer.evaluation.bench.shards import episode_range, parse_shard, read_units, unit_path, write_unit
from safety_layer.evaluation.config import SafetyEvalPipelineConfig


def cpu_count() -> int:
    """The cores this process may run on (os.process_cpu_count of Python 3.13)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@dataclass
class BenchArgs:
    # A protocol YAML path or the name of a shipped one (safety_layer/configs/bench/).
    protocol: str = "bowl-v1"
    # dev: use freely while developing; test: once per release, refused if its seeds were ever used.
    split: str = "dev"
    output_dir: Path | None = None
    # Worker processes, each with its own env, policy, layer and detector. Results do not depend on it.
    workers: int = field(default_factory=cpu_count)
    # i/n: run only the shards k with k mod n = i (one of n machines); merge the folders afterwards.
    shard: str | None = None
    # dev only: run these suites / conditions of the protocol (comma-separated names).
    suites: str | None = None
    conditions: str | None = None
    # The committed results whose seeds a test split must not use.
    committed_results: Path = Path("eval/results")


def commit() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    return head + (" (with uncommitted changes)" if dirty else "")


def _plan(args: BenchArgs, base: SafetyEvalPipelineConfig) -> tuple[BenchPlan, Path]:
    protocol, path = load_protocol(args.protocol)
    names = [None if v is None else [n.strip() for n in v.split(",") if n.strip()] for v in (args.suites, args.conditions)]
    cells = select(protocol, args.split, *names)
    if base.env.type != protocol.env_type:
        raise ProtocolError(f"protocol {protocol.name} is for --env.type={protocol.env_type}, not {base.env.type}")
    if args.split == "test":
        check_test_seeds(protocol, path, args.committed_results)
    identity = {"protocol": protocol.name, "version": protocol.version, "sha256": file_sha256(path),
                "split": args.split, "cells": [[s.name, [c.name for c in cs]] for s, cs in cells]}
    return BenchPlan(protocol, args.split, cells, identity), path


def run_bench(args: BenchArgs, base: SafetyEvalPipelineConfig, command: str) -> dict | None:
    """Runs this machine's unfinished shards; returns the report once every shard is in OUT, else None."""
    if args.output_dir is None:
        raise ProtocolError("--output_dir=DIR is required (a rerun into the same folder resumes)")
    if args.workers < 1:
        raise ProtocolError(f"--workers={args.workers}: must be >= 1")
    plan, path = _plan(args, base)
    shard = parse_shard(args.shard, plan.protocol.n_shards)
    out = Path(args.output_dir)
    read_units(out, plan.identity)  # a folder of another run fails before any episode
    result = run_shards(base, plan, out, args.workers, shard)
    meta = {"protocol": {"name": plan.protocol.name, "version": plan.protocol.version, "file": str(path),
                         "sha256": plan.identity["sha256"]},
            "split": args.split, "identity": plan.identity, "commit": commit(), "command": command,
            "workers": args.workers, "fps": result["fps"],
            # This invocation's episodes and their wall time (a resumed run counts only what it ran).
            "episodes_run": result["episodes"], "episodes_wall_s": result["episodes_wall_s"]}
    (out / "run.json").write_text(json.dumps(meta, indent=1))
    return _report_if_complete(out, plan, path, meta)


def expected_units(plan: BenchPlan) -> set[tuple[int, str, str]]:
    protocol = plan.protocol
    return {(k, s.name, c.name) for s, conditions in plan.cells for c in conditions for k in range(protocol.n_shards)
            if len(episode_range(protocol, k, protocol.suite_episodes(s)))}


def _report_if_complete(out: Path, plan: BenchPlan, path: Path, meta: dict) -> dict | None:
    units = read_units(out, plan.identity)
    missing = sorted(expected_units(plan) - set(units))
    if missing:
        logging.info("safety-bench: %d units (shard, suite, condition) are not in %s yet, e.g. %s; run their "
                     "shards (--shard=i/n) and `safety-bench merge`", len(missing), out, missing[:3])
        return None
    return write_report(out, plan.protocol, units, meta)


def merge(dirs: list[Path], out: Path) -> dict:
    """Gathers the shards of one protocol run from several folders into `out` and writes the report."""
    metas = []
    for d in dirs:
        if not (Path(d) / "run.json").is_file():
            raise ProtocolError(f"{d}: no run.json; pass the --output_dir folders of safety-bench runs")
        metas.append(json.loads((Path(d) / "run.json").read_text()))
    for d, meta in zip(dirs, metas, strict=True):
        if meta["identity"] != metas[0]["identity"]:
            raise ProtocolError(f"{d} ran {meta['identity']}, {dirs[0]} ran {metas[0]['identity']}: only "
                                "shards of the same protocol file, split and selection merge")
    identity = metas[0]["identity"]
    merged: dict[tuple[int, str, str], tuple[Path, list[dict]]] = {}
    for d in dirs:
        for unit, episodes in read_units(Path(d), identity).items():
            if unit in merged and merged[unit][1] != episodes:
                raise ProtocolError(f"shard {unit[0]}'s {unit[1]}.{unit[2]} differs between {merged[unit][0]} and "
                                    f"{d}; each shard must run once")
            merged[unit] = d, episodes
    for unit, (_, episodes) in merged.items():
        if not unit_path(out, *unit).is_file():
            write_unit(out, *unit, identity, episodes)
    protocol, path = load_protocol(metas[0]["protocol"]["file"])
    if file_sha256(path) != identity["sha256"]:
        raise ProtocolError(f"{path} changed since the shards ran (sha256 {identity['sha256']})")
    cells = select(protocol, identity["split"], None, None)
    names = dict(identity["cells"])
    plan = BenchPlan(protocol, identity["split"],
                     [(s, [c for c in cs if c.name in names[s.name]]) for s, cs in cells if s.name in names], identity)
    meta = {**metas[0], "command": " ; ".join(dict.fromkeys(m["command"] for m in metas)),
            "commit": " ; ".join(dict.fromkeys(m["commit"] for m in metas)),
            # The machines ran side by side: their episodes add up, the slowest one's time is the run's.
            "episodes_run": sum(m["episodes_run"] for m in metas),
            "episodes_wall_s": max(m["episodes_wall_s"] for m in metas)}
    (Path(out) / "run.json").write_text(json.dumps(meta, indent=1))
    report = _report_if_complete(Path(out), plan, path, meta)
    if report is None:
        raise ProtocolError(f"merged into {out}, but shards are still missing (see the log): run them and merge again")
    return report
