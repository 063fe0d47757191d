"""The layer stays env-agnostic: no Python source under safety_layer/ imports or names the door env.
(Its presets, YAML data under safety_layer/configs, may describe a door setup.)"""

import ast
import re
from pathlib import Path

SAFETY_LAYER = Path(__file__).resolve().parents[2] / "safety_layer"


def sources() -> list[Path]:
    files = sorted(SAFETY_LAYER.rglob("*.py"))
    assert len(files) > 20  # the tree was found
    return files


def test_no_safety_layer_module_imports_the_door_env():
    offenders = []
    for path in sources():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{path}:{node.lineno} imports {n}" for n in names if n.split(".")[0] == "lerobot_env_door"]
    assert not offenders


def test_no_safety_layer_source_names_the_door():
    word = re.compile(r"lerobot_env_door|\bdoor\b", re.IGNORECASE)
    offenders = [f"{path}:{i}: {line.strip()}" for path in sources()
                 for i, line in enumerate(path.read_text().splitlines(), 1) if word.search(line)]
    assert not offenders, "safety_layer/ must not know the door env:\n" + "\n".join(offenders)
