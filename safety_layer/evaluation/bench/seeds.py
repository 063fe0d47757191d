"""The overlap rule of `--split=test`: its seeds are used by no dev seed and no committed result
(docs/decisions/0024-benchmark-protocol.md).

Committed results store their seeds three ways, each read exactly but the last: an eval_info.json's
`per_episode[].seed`, a safety-bench run's episode records (`per_episode/SUITE/CONDITION.json`, a shard's
`episodes`), and the commands in RUN.md and other text files (`--seed=S` with `--eval.n_episodes=N` or
`--n_episodes=N` in the same command: the seeds S .. S + N - 1; S alone without a count).
"""

import json
import re
from pathlib import Path

from safety_layer.evaluation.bench.protocol import BenchProtocol, ProtocolError

_SEED = re.compile(r"--seed[= ](\d+)")
_COUNT = re.compile(r"n_episodes[= ](\d+)")
TEXT_SUFFIXES = (".md", ".sh", ".txt")
# The keys under which result files list their episodes: eval_info.json's, a bench shard's.
EPISODE_LISTS = ("per_episode", "episodes")


def _episode_seeds(records: list) -> set[int]:
    return {e["seed"] for e in records if isinstance(e, dict) and isinstance(e.get("seed"), int)}


def _json_seeds(value, top: bool = False) -> set[int]:
    if isinstance(value, dict):
        seeds = set()
        for key, item in value.items():
            if key in EPISODE_LISTS and isinstance(item, list):
                seeds |= _episode_seeds(item)
            else:
                seeds |= _json_seeds(item)
        return seeds
    if isinstance(value, list):
        if top and value and all(isinstance(e, dict) and "episode_ix" in e for e in value):
            return _episode_seeds(value)  # a bench's per_episode/SUITE/CONDITION.json
        return set().union(*(_json_seeds(v) for v in value)) if value else set()
    return set()


def command_seeds(text: str) -> set[int]:
    """The seeds the commands in `text` ran (continuation lines joined)."""
    seeds = set()
    for command in text.replace("\\\n", " ").splitlines():
        counts = [int(n) for n in _COUNT.findall(command)]
        for start in (int(s) for s in _SEED.findall(command)):
            seeds |= set(range(start, start + (counts[-1] if counts else 1)))
    return seeds


def committed_seeds(root: Path) -> dict[Path, set[int]]:
    """Each result file under `root` that names seeds -> those seeds."""
    found: dict[Path, set[int]] = {}
    for path in sorted(p for p in Path(root).rglob("*") if p.is_file()):
        if path.suffix == ".json":
            try:
                seeds = _json_seeds(json.loads(path.read_text()), top=True)
            except (json.JSONDecodeError, UnicodeDecodeError):
                continue
        elif path.suffix in TEXT_SUFFIXES:
            seeds = command_seeds(path.read_text(errors="replace"))
        else:
            continue
        if seeds:
            found[path] = seeds
    return found


def _ranges(seeds: list[int]) -> str:
    spans, start = [], None
    for i, seed in enumerate(seeds):
        start = seed if start is None else start
        if i + 1 == len(seeds) or seeds[i + 1] != seed + 1:
            spans.append(str(start) if start == seed else f"{start}-{seed}")
            start = None
    return ", ".join(spans)


def check_test_seeds(protocol: BenchProtocol, where: Path, results_root: Path) -> None:
    """Refuses a protocol whose test seeds overlap a committed result's, naming the seeds and the file
    (the dev overlap is refused when the protocol loads)."""
    if not Path(results_root).is_dir():
        raise ProtocolError(f"--committed_results={results_root}: no such folder; --split=test checks its "
                            "seeds against the committed results (eval/results in a clone)")
    test = set(protocol.seed_range("test"))
    by_file = {path: seeds & test for path, seeds in committed_seeds(results_root).items() if seeds & test}
    if by_file:
        lines = "; ".join(f"{_ranges(sorted(seeds))} in {path}" for path, seeds in sorted(by_file.items()))
        raise ProtocolError(f"safety-bench protocol {where}: its test seeds overlap committed results: {lines}. "
                            "Test seeds must be unused: move seeds.test.start to an unused range (a new "
                            "protocol version)")
