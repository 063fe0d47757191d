#!/usr/bin/env bash
# The project's test command: installs what is missing, then runs the fast test suite.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -m slow`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE=1 UV_PYTHON_DOWNLOADS=never
uv run --frozen pytest -q "$@"
