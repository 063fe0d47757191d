#!/usr/bin/env bash
# Installs everything a fresh Debian machine lacks for this project, then the Python environment.
# Idempotent: safe to run again; each step is skipped when already satisfied.
set -euo pipefail
cd "$(dirname "$0")/.."

SYSTEM_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libglib2.0-0 ffmpeg)
missing=()
for pkg in "${SYSTEM_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if ((${#missing[@]})); then
  echo "[setup] installing system packages: ${missing[*]}"
  SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

export UV_PYTHON_DOWNLOADS=never
if ! command -v uv >/dev/null 2>&1 || ! uv --version >/dev/null 2>&1; then
  echo "[setup] installing uv"
  python3 -m pip install -q uv
fi
# --compile-bytecode: this machine sets PYTHONDONTWRITEBYTECODE, so without it every process compiles
# torch and lerobot from source as it imports them (32 s of CPU against 13 s with bytecode, for
# `import torch, lerobot.policies.factory, lerobot.envs.factory, mujoco`); compiling once takes 1-2 min.
echo "[setup] syncing the Python environment (uv sync --frozen --compile-bytecode)"
uv sync --frozen --compile-bytecode
