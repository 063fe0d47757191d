"""Every console script that a pyproject.toml of the workspace declares answers `--help` with its usage:
a user's first command must not fail. The list is read from the pyproject files, so a new script is
covered without editing this test.

Each script spends about 25 s of CPU importing torch and lerobot, two minutes one after another on two
cores. So one driver process imports those third-party packages once and forks a child per script,
which runs the script's installed entry point with `--help` from outside the repo; the children run at
the same time."""

import importlib.metadata
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# Third-party only: the project's own modules are imported by each child, as its script would.
SHARED_IMPORTS = ("torch", "torchvision", "lerobot.configs", "lerobot.policies", "lerobot.envs",
                  "lerobot.datasets.lerobot_dataset")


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


def _run_help(name: str, out_dir: Path) -> int:
    """In a forked child: `name --help` through its installed entry point, output to files; the exit code."""
    for fd, suffix in ((1, "stdout"), (2, "stderr")):
        os.dup2(os.open(out_dir / f"{name}.{suffix}", os.O_WRONLY | os.O_CREAT | os.O_TRUNC), fd)
    sys.argv = [str(Path(sys.executable).parent / name), "--help"]
    try:
        (entry_point,) = importlib.metadata.entry_points(group="console_scripts", name=name)
        code = entry_point.load()()
    except SystemExit as e:
        code = e.code
    except BaseException:
        import traceback

        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    return code if isinstance(code, int) else (0 if code is None else 1)


def drive(names: list[str], out_dir: Path) -> dict[str, int]:
    """The driver: shared imports once, then one forked child per script, all running at once."""
    for module in SHARED_IMPORTS:
        importlib.import_module(module)
    sys.stdout.flush()  # or the children would each write out what the imports left in the buffers
    sys.stderr.flush()
    children = {}
    for name in names:
        pid = os.fork()
        if pid == 0:
            os._exit(_run_help(name, out_dir))
        children[pid] = name
    codes = {}
    while children:
        pid, status = os.wait()
        codes[children.pop(pid)] = os.waitstatus_to_exitcode(status)
    return codes


@pytest.fixture(scope="session")
def help_results(tmp_path_factory) -> dict[str, tuple[int, str, str]]:
    """Script name -> (exit code, stdout, stderr) of its `--help`, for every installed script."""
    out_dir = tmp_path_factory.mktemp("help")
    installed = [name for name in SCRIPTS if (Path(sys.executable).parent / name).is_file()]
    driver = subprocess.run([sys.executable, __file__, str(out_dir), *installed], capture_output=True, text=True,
                            cwd=out_dir, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"})
    assert driver.returncode == 0, f"the --help driver failed:\n{driver.stderr[-3000:]}"
    codes = json.loads(driver.stdout.splitlines()[-1])
    return {name: (code, (out_dir / f"{name}.stdout").read_text(), (out_dir / f"{name}.stderr").read_text())
            for name, code in codes.items()}


def test_the_workspace_declares_the_known_scripts():
    assert {"safety-eval", "safety-demo", "safety-train-detector", "bowl-record"} <= set(SCRIPTS)


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_help_exits_0_and_prints_usage(name, help_results):
    assert name in help_results, f"{name} (declared in {SCRIPTS[name]}) is not installed: run `uv sync`"
    code, stdout, stderr = help_results[name]
    assert code == 0, f"`{name} --help` exited {code}:\n{stderr[-3000:]}"
    assert "usage:" in stdout.lower(), f"`{name} --help` printed no usage line:\n{stdout[:2000]}"


if __name__ == "__main__":  # the driver, run by `help_results` in the output directory
    print(json.dumps(drive(sys.argv[2:], Path(sys.argv[1]))))
