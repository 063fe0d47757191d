"""`safety-bench`: a frozen protocol for one policy, detector and success model, one report.

    uv run safety-bench --protocol=bowl-v1 --split=dev --output_dir=OUT \
        --policy.path=CKPT --detector.path=DET --success_model.path=SM [--detector.threshold=conformal] \
        [--workers=N] [--shard=i/n] [--suites=paper,unseen] [--conditions=no_layer,layer] [--layer.<field>=V]
    uv run safety-bench merge OUT_0 OUT_1 ... --output_dir=OUT

The flags of the bench are parsed here; every other flag is safety-eval's (the policy, the env, the
artifacts, `--layer.*`), except the ones the protocol sets (seed, episodes, anomalies, safety);
`--env.type` defaults to the protocol's. The run
itself is `safety_layer.evaluation.bench.command` (docs/decisions/0024-benchmark-protocol.md).
"""

import logging
import shlex
import sys
from dataclasses import fields
from pathlib import Path

import draccus
from lerobot.utils.import_utils import register_third_party_plugins

from safety_layer.cli.eval import check_policy_path, parse_config
from safety_layer.evaluation.bench.command import BenchArgs, merge, run_bench
from safety_layer.evaluation.bench.protocol import ProtocolError, load_protocol

# Set by the protocol, per suite and condition.
PROTOCOL_FLAGS = ("--seed", "--eval.n_episodes", "--anomalies", "--safety", "--rerun", "--videos")


def split_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(the bench's own flags, safety-eval's); a flag the protocol sets is refused."""
    own = {f"--{f.name}" for f in fields(BenchArgs)}
    mine, rest = [], []
    for arg in argv:
        name = arg.split("=", 1)[0]
        (mine if name in own else rest).append(arg)
        if name in PROTOCOL_FLAGS:
            raise ProtocolError(f"{arg}: set by the protocol for each suite and condition; drop it (a dev run "
                                "can pick --suites and --conditions)")
    return mine, rest


def run(argv: list[str] | None = None) -> dict | None:
    """The bench or the merge; returns the report once every shard is in, else None."""
    logging.basicConfig(level=logging.INFO)
    argv = sys.argv[1:] if argv is None else argv
    command = shlex.join(["safety-bench", *argv])
    if "--help" in argv or "-h" in argv:
        print(__doc__)
        draccus.parse(BenchArgs, args=["--help"])  # the bench's own flags; exits
    register_third_party_plugins()
    try:
        if argv[:1] == ["merge"]:
            dirs = [Path(a) for a in argv[1:] if not a.startswith("--")]
            outs = [a.split("=", 1)[1] for a in argv[1:] if a.startswith("--output_dir=")]
            if not dirs or len(outs) != 1:
                raise ProtocolError("usage: safety-bench merge DIR [DIR ...] --output_dir=OUT")
            return merge(dirs, Path(outs[0]))
        mine, rest = split_args(argv)
        args = draccus.parse(BenchArgs, args=mine)
        check_policy_path(rest)
        if not any(a.startswith("--env.type=") for a in rest):
            rest.append(f"--env.type={load_protocol(args.protocol)[0].env_type}")
        out = args.output_dir or Path("outputs/bench")
        base = parse_config([*rest, f"--output_dir={out / 'base'}", "--eval.batch_size=1", "--rerun=false"])
        return run_bench(args, base, command)
    except ProtocolError as error:
        raise SystemExit(f"safety-bench: {error}") from None


def main(argv: list[str] | None = None) -> None:
    """The console script: exits 0 once the run is done (its report is OUT/report.md)."""
    run(argv)


if __name__ == "__main__":
    main()
