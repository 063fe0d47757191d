"""Every console script that a pyproject.toml of the workspace declares answers `--help` with its usage:
a user's first command must not fail. The list is read from the pyproject files, so a new script is
covered without editing this test."""

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def workspace_pyprojects() -> list[Path]:
    root = tomllib.loads((REPO / "pyproject.toml").read_text())
    members = root["tool"]["uv"]["workspace"]["members"]
    return [REPO / "pyproject.toml", *(REPO / member / "pyproject.toml" for member in members)]


def console_scripts() -> dict[str, str]:
    """Script name -> the pyproject.toml that declares it."""
    scripts = {}
    for path in workspace_pyprojects():
        for name in tomllib.loads(path.read_text())["project"].get("scripts", {}):
            scripts[name] = str(path.relative_to(REPO))
    return scripts


SCRIPTS = console_scripts()


def test_the_workspace_declares_the_known_scripts():
    assert {"safety-eval", "safety-demo", "safety-train-detector", "bowl-record"} <= set(SCRIPTS)


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_help_exits_0_and_prints_usage(name, tmp_path):
    script = Path(sys.executable).parent / name
    assert script.is_file(), f"{name} (declared in {SCRIPTS[name]}) is not installed: run `uv sync`"
    # From outside the repo: an installed script must not depend on the working directory.
    result = subprocess.run([str(script), "--help"], capture_output=True, text=True, cwd=tmp_path, timeout=300,
                            env={**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"})
    assert result.returncode == 0, f"`{name} --help` exited {result.returncode}:\n{result.stderr[-3000:]}"
    assert "usage:" in result.stdout.lower(), f"`{name} --help` printed no usage line:\n{result.stdout[:2000]}"
