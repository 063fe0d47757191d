"""The YAML presets shipped with the package: layer presets (`safety/`), detector recipes (`detector/`),
lerobot-train recipes (`policy/`), safety-eval recipes (`eval/`), safety-bench protocols (`bench/`) and
safety-demo schedules (`demo/`).

They are package data, found through `importlib.resources`, so a command finds them from any working
directory and from an installed wheel. A command that takes a preset accepts either a path to a YAML
file or the name of a shipped one (`bowl`, `cpu-small`, `octo-cpu-small.yaml`).
"""

from importlib.resources import files
from pathlib import Path

KINDS = ("safety", "detector", "policy", "eval", "bench", "demo")


def preset_dir(kind: str) -> Path:
    """The folder of the shipped presets of one kind."""
    if kind not in KINDS:
        raise ValueError(f"no preset kind {kind!r}; the kinds are {list(KINDS)}")
    return Path(str(files(__name__) / kind))


def available(kind: str) -> list[str]:
    """The names of the shipped presets of one kind, without their .yaml suffix."""
    return sorted(p.stem for p in preset_dir(kind).glob("*.yaml"))


def find_preset(kind: str, name: str) -> Path | None:
    """The shipped preset called `name` (with or without .yaml), or None."""
    path = preset_dir(kind) / (name if name.endswith(".yaml") else f"{name}.yaml")
    return path if path.is_file() else None


def resolve_preset_path(kind: str, path_or_name: str | Path) -> Path:
    """A YAML file given by path, else the shipped preset of that name; a clear error otherwise."""
    path = Path(path_or_name)
    if path.is_file():
        return path
    found = find_preset(kind, path.name)
    if found is not None and path.parent == Path():
        return found
    raise FileNotFoundError(f"no {kind} preset {str(path_or_name)!r}: give a path to a YAML file or one of the "
                            f"shipped {kind} presets {available(kind)} (in {preset_dir(kind)})")
