"""Shared by the eval scripts: print a result as JSON and, when asked, write it to a file."""

import json
from pathlib import Path


def emit(result: dict, output: Path | None) -> None:
    text = json.dumps(result, indent=2)
    print(text)
    if output:
        output.parent.mkdir(parents=True, exist_ok=True)
        output.write_text(text)
