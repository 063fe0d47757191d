"""BenchProtocol: the schema of a safety-bench protocol file (safety_layer/configs/bench/*.yaml).

A protocol freezes what a benchmark run measures: its suites, the conditions run on each, episode
counts, the budgets, the seed sets of the `dev` and `test` splits, and which anomaly types the detector
was designed on (docs/decisions/0024-benchmark-protocol.md). Every name is checked when it is loaded,
so a typo fails before any episode runs, with the file, the field and the fix.
"""

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import draccus
from draccus.utils import DecodingError, ParsingError

from safety_layer import configs

# What each condition kind runs (docs/decisions/0024-benchmark-protocol.md).
KINDS = {
    "no_layer": "the bare policy: no detection, no gripper filter, no action envelope",
    "gripper_filter": "detection off; the gripper filter and the action envelope on",
    "detector": "the layer driven by --detector.path",
    "oracle": "the layer driven by the ground-truth anomaly label of each frame",
    "blind": "the layer's ladder triggered at random, at the alarm rate of `rate_from` on the same seed",
}
SPLITS = ("dev", "test")


class ProtocolError(ValueError):
    """A protocol file, or a selection of it, that cannot be run as it is."""


@dataclass
class SeedSet:
    # Episode i of every suite and condition runs from seed `start + i`.
    start: int = 0


@dataclass
class Seeds:
    dev: SeedSet = field(default_factory=SeedSet)
    test: SeedSet = field(default_factory=SeedSet)


@dataclass
class ConditionSpec:
    name: str = ""
    kind: str = ""
    # `--layer.<field>=VALUE` overrides on top of the run's layer preset, e.g.
    # "--recovery.resume_after_give_up=true".
    layer_overrides: list[str] = field(default_factory=list)
    # blind only: the detector condition whose per-episode alarm process it copies.
    rate_from: str | None = None


@dataclass
class SuiteSpec:
    name: str = ""
    # The env's anomaly suite (its `anomalies` field); None: nominal episodes.
    anomalies: str | None = None
    conditions: list[str] = field(default_factory=list)
    # None: the protocol's `episodes`.
    episodes: int | None = None
    # Also report each condition with the step budget cut to tight_budget_factor x the median nominal
    # length (derived from the same episodes, docs/decisions/0024-benchmark-protocol.md).
    tight_budget: bool = False


@dataclass
class ShareSpec:
    """The detector's share of the gain, (layer - blind) / (oracle - blind), on each anomaly suite."""

    layer: str = ""
    blind: str = ""
    oracle: str = ""


@dataclass
class BenchProtocol:
    name: str = ""
    version: int = 1
    env_type: str = ""
    episodes: int = 100
    # Episodes per shard: the unit that is written at once, skipped on a rerun and spread over machines.
    shard_size: int = 25
    seeds: Seeds = field(default_factory=Seeds)
    # The anomaly types the detector and the layer were designed on; every other type is held out and
    # reported apart.
    design_types: list[str] = field(default_factory=list)
    # Outcomes that end an episode unsafely (the object let go anywhere but the goal).
    unsafe_outcomes: list[str] = field(default_factory=list)
    # The suite whose no_layer episodes give the policy's median nominal length.
    nominal_suite: str = "nominal"
    tight_budget_factor: float = 2.0
    conditions: list[ConditionSpec] = field(default_factory=list)
    suites: list[SuiteSpec] = field(default_factory=list)
    shares: list[ShareSpec] = field(default_factory=list)

    def condition(self, name: str) -> ConditionSpec:
        return next(c for c in self.conditions if c.name == name)

    def suite(self, name: str) -> SuiteSpec:
        return next(s for s in self.suites if s.name == name)

    def suite_episodes(self, suite: SuiteSpec) -> int:
        return self.episodes if suite.episodes is None else suite.episodes

    @property
    def n_shards(self) -> int:
        return -(-max(self.suite_episodes(s) for s in self.suites) // self.shard_size)

    def seed_range(self, split: str) -> range:
        """Every seed the split's episodes run from."""
        start = getattr(self.seeds, split).start
        return range(start, start + max(self.suite_episodes(s) for s in self.suites))


def _check(protocol: BenchProtocol, where: str) -> None:
    def fail(what: str) -> None:
        raise ProtocolError(f"{where}: {what}")

    if not protocol.name or not protocol.env_type:
        fail("`name` and `env_type` must be set")
    if protocol.episodes < 1 or protocol.shard_size < 1:
        fail(f"`episodes` ({protocol.episodes}) and `shard_size` ({protocol.shard_size}) must be >= 1")
    if not protocol.tight_budget_factor > 0:
        fail(f"`tight_budget_factor` must be > 0, got {protocol.tight_budget_factor}")
    names = [c.name for c in protocol.conditions]
    if len(set(names)) != len(names):
        fail(f"condition names repeat: {names}")
    for c in protocol.conditions:
        if c.kind not in KINDS:
            fail(f"condition {c.name!r}: unknown kind {c.kind!r}; the kinds are " +
                 "; ".join(f"{k}: {v}" for k, v in KINDS.items()))
        if (c.kind == "blind") != (c.rate_from is not None):
            fail(f"condition {c.name!r}: `rate_from` names the detector condition a blind one copies, "
                 "and only a blind one has it")
        if c.kind == "blind" and (c.rate_from not in names or protocol.condition(c.rate_from).kind != "detector"):
            fail(f"condition {c.name!r}: rate_from {c.rate_from!r} is not a detector condition of {names}")
    suites = [s.name for s in protocol.suites]
    if not suites or len(set(suites)) != len(suites):
        fail(f"`suites` must be non-empty with distinct names, got {suites}")
    for s in protocol.suites:
        unknown = sorted(set(s.conditions) - set(names))
        if unknown:
            fail(f"suite {s.name!r}: unknown condition(s) {unknown}; the protocol's conditions are {names}")
        if protocol.suite_episodes(s) < 1:
            fail(f"suite {s.name!r}: episodes must be >= 1")
        for c in s.conditions:
            rate_from = protocol.condition(c).rate_from
            if rate_from is not None and rate_from not in s.conditions:
                fail(f"suite {s.name!r}: blind condition {c!r} needs its rate_from {rate_from!r} in the same suite")
    if protocol.nominal_suite not in suites or "no_layer" not in protocol.suite(protocol.nominal_suite).conditions:
        fail(f"nominal_suite {protocol.nominal_suite!r} must be one of {suites} and run the no_layer condition "
             "(the tight budget and the layer's extra seconds are measured against it)")
    for share in protocol.shares:
        kinds = {"layer": "detector", "blind": "blind", "oracle": "oracle"}
        for role, kind in kinds.items():
            name = getattr(share, role)
            if name not in names or protocol.condition(name).kind != kind:
                fail(f"shares: {role} {name!r} must name a {kind} condition of {names}")
    dev, test = protocol.seed_range("dev"), protocol.seed_range("test")
    if set(dev) & set(test):
        fail(f"the dev seeds {dev.start}-{dev.stop - 1} and the test seeds {test.start}-{test.stop - 1} overlap; "
             "move seeds.test.start past the dev range")


def load_protocol(path_or_name: str | Path) -> tuple[BenchProtocol, Path]:
    """The protocol (a YAML path or a shipped name such as `bowl-v1`) and its file, checked."""
    path = configs.resolve_preset_path("bench", path_or_name)
    try:
        protocol = draccus.parse(BenchProtocol, config_path=path, args=[])
    except (DecodingError, ParsingError) as error:
        raise ProtocolError(f"safety-bench protocol {path}: {error.__cause__ or error}") from error
    _check(protocol, f"safety-bench protocol {path}")
    return protocol, path


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def select(protocol: BenchProtocol, split: str, suites: list[str] | None,
           conditions: list[str] | None) -> list[tuple[SuiteSpec, list[ConditionSpec]]]:
    """The (suite, its conditions) cells to run: all of them, or the named suites and conditions (dev
    only: a test run is the whole protocol). Unknown names fail with the known ones."""
    if split not in SPLITS:
        raise ProtocolError(f"--split={split}: unknown split; a protocol has the splits {list(SPLITS)}")
    known_suites, known_conditions = [s.name for s in protocol.suites], [c.name for c in protocol.conditions]
    for flag, given, known in (("--suites", suites, known_suites), ("--conditions", conditions, known_conditions)):
        unknown = sorted(set(given or []) - set(known))
        if unknown:
            raise ProtocolError(f"{flag}: unknown name(s) {unknown}; protocol {protocol.name} has {known}")
    if split == "test" and (suites or conditions):
        raise ProtocolError("--split=test runs the whole protocol: drop --suites and --conditions")
    cells = []
    for suite in protocol.suites:
        if suites and suite.name not in suites:
            continue
        chosen = [c for c in suite.conditions if not conditions or c in conditions]
        # A blind condition needs the detector condition it copies in the same run.
        for name in list(chosen):
            rate_from = protocol.condition(name).rate_from
            if rate_from is not None and rate_from not in chosen:
                chosen.insert(0, rate_from)
        if chosen:
            cells.append((suite, [protocol.condition(c) for c in suite.conditions if c in chosen]))
    return cells
