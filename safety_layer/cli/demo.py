"""`safety-demo`: the whole pipeline, from expert demos to a table of the layer against the bare policy
and a blind pause, and the Rerun recordings of its most instructive episodes.

    uv run safety-demo                          # the small schedule (safety_layer/configs/demo/small.yaml)
    uv run safety-demo --preset=full            # the full-size schedule behind the reported results
    uv run safety-demo --output_dir=outputs/demo2 --n_expert_episodes=100   # any DemoConfig field

Every step is cached under --output_dir, so a rerun resumes. The steps are
`safety_layer.demo.pipeline`; the sizes are `safety_layer.demo.config.DemoConfig`.
"""

import sys

import draccus

from safety_layer.configs import resolve_preset_path
from safety_layer.demo.config import DemoConfig, check_demo_config
from safety_layer.demo.pipeline import run_demo

PRESET_FLAG = "--preset="


def parse_config(argv: list[str]) -> DemoConfig:
    """`--preset=NAME_OR_PATH` (default `small`) picks the schedule; every other flag overrides its fields."""
    presets = [a[len(PRESET_FLAG):] for a in argv if a.startswith(PRESET_FLAG)]
    rest = [a for a in argv if not a.startswith(PRESET_FLAG)]
    preset = resolve_preset_path("demo", presets[-1] if presets else "small")
    return check_demo_config(draccus.parse(DemoConfig, config_path=preset, args=rest))


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if "--help" in argv or "-h" in argv:
        print(__doc__)  # --preset, which draccus's usage below does not list
    print(run_demo(parse_config(argv)))


if __name__ == "__main__":
    main()
