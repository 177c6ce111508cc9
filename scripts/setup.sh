#!/usr/bin/env bash
# Set up whatever is missing on a fresh machine, idempotently: FFmpeg (LeRobot's video decoder), a
# Python 3.12 virtual environment in .venv, and this package with its test extras. Safe to rerun; it
# reinstalls the package only when pyproject.toml changed.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v ffmpeg >/dev/null 2>&1; then
  echo "[setup] installing ffmpeg (torchcodec decodes LeRobot videos with it)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq ffmpeg >/dev/null \
    || echo "[setup] warning: could not install ffmpeg; LeRobot falls back to pyav for decoding"
fi

if [ ! -x .venv/bin/python ]; then
  PY=""
  # pyenv shims exist even for versions that are not selected, so each candidate is run, not just found.
  for candidate in "python3.12" "env PYENV_VERSION=3.12.1 python" "python3"; do
    if $candidate -c 'import sys; assert sys.version_info >= (3, 12)' >/dev/null 2>&1; then PY=$candidate; break; fi
  done
  if [ -z "$PY" ]; then echo "[setup] error: LeRobot 0.6.1 needs Python >= 3.12 (python3.12 or pyenv 3.12.1)"; exit 1; fi
  echo "[setup] creating .venv with $($PY --version)"
  $PY -m venv .venv
fi

stamp=.venv/.cyclemanip-installed
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "[setup] installing lerobot-cyclemanip and its dependencies (first time: ~3 minutes, ~6 GB)"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e '.[test]'
  echo "$want" > "$stamp"
fi
