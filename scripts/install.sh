#!/usr/bin/env bash
# One-shot set-up on a fresh Debian/Ubuntu machine: system packages, a venv in .venv, and
# visadapt with its dev extra. Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v chromium >/dev/null 2>&1; then
  # Chromium renders the recorded Meshcat scenes headlessly (tests/test_viz.py).
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -q
  $SUDO apt-get install -y -q chromium
fi
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[dev,fast,mujoco,vision]"
