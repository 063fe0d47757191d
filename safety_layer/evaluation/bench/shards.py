"""Shards: a protocol's episodes in chunks of `shard_size` episode indices, every suite and condition
of those indices in one shard, so a shard holds whole paired comparisons.

Each suite x condition of a shard (a unit) is written to OUT/shards/shard_KKKK/SUITE.CONDITION.json once
all its episodes have ended, by a rename, so an interrupted run leaves finished units whole and no
partial one; a rerun skips the finished ones. `--shard=i/n` runs the shards k with k % n == i, so n
machines share a protocol (a blind condition and the detector condition it copies stay on one
machine); `merge` gathers them.
"""

import json
import os
from pathlib import Path

from safety_layer.evaluation.bench.protocol import BenchProtocol, ProtocolError


def parse_shard(value: str | None, n_shards: int) -> tuple[int, int]:
    """`--shard=i/n` -> (i, n); None -> (0, 1). Out-of-range values fail with the valid ones."""
    if value is None:
        return 0, 1
    try:
        i, n = (int(part) for part in value.split("/"))
    except ValueError:
        raise ProtocolError(f"--shard={value}: expected i/n with integers, e.g. --shard=0/4") from None
    if n < 1 or not 0 <= i < n:
        raise ProtocolError(f"--shard={value}: the index i must be in 0..n-1 (n >= 1), e.g. --shard=0/{max(n, 1)}")
    if n > n_shards:
        raise ProtocolError(f"--shard={value}: the protocol has {n_shards} shards, so n must be <= {n_shards}")
    return i, n


def shard_ids(protocol: BenchProtocol, index: int, count: int) -> list[int]:
    return [k for k in range(protocol.n_shards) if k % count == index]


def episode_range(protocol: BenchProtocol, shard: int, episodes: int) -> range:
    """The episode indices of a suite with `episodes` episodes that fall in this shard."""
    start = shard * protocol.shard_size
    return range(min(start, episodes), min(start + protocol.shard_size, episodes))


def unit_path(out: Path, shard: int, suite: str, condition: str) -> Path:
    return Path(out) / "shards" / f"shard_{shard:04d}" / f"{suite}.{condition}.json"


def write_unit(out: Path, shard: int, suite: str, condition: str, identity: dict, episodes: list[dict]) -> None:
    """One suite x condition of one shard, atomically: a reader (or a rerun after a crash) sees the whole
    file or none."""
    path = unit_path(out, shard, suite, condition)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps({"identity": identity, "shard": shard, "suite": suite, "condition": condition,
                               "episodes": episodes}, indent=1))
    os.replace(tmp, path)


def read_units(out: Path, identity: dict) -> dict[tuple[int, str, str], list[dict]]:
    """The finished (shard, suite, condition) units under `out`, each checked to belong to the same
    protocol file, split and selection."""
    units = {}
    for path in sorted((Path(out) / "shards").glob("shard_*/*.json")):
        content = json.loads(path.read_text())
        if content["identity"] != identity:
            raise ProtocolError(f"{path} was written by another protocol, split or selection "
                                f"({content['identity']}, this run: {identity}); use another --output_dir")
        units[(content["shard"], content["suite"], content["condition"])] = content["episodes"]
    return units
