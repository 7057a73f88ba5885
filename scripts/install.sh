#!/usr/bin/env bash
# Set-up from a clone on Debian/Ubuntu: a venv with visadapt installed editable, every
# version pinned by constraints.txt (the environment CI tests). Safe to re-run: an existing
# venv is reused and pip changes only what is missing or differs from the pins.
#
#   bash scripts/install.sh         the runtime: visadapt and numba (the compiled hot path,
#                                   compiled once here by 'visadapt warmup')
#   bash scripts/install.sh --dev   + the test extras: dev, mujoco, vision, Debian's chromium
#
# The venv is .venv in the clone, or $VENV (e.g. VENV=/tmp/v bash scripts/install.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
dev=0
for arg in "$@"; do
  case "$arg" in
    --dev) dev=1 ;;
    -h|--help) sed -n '2,10p' "$0" | cut -c3-; exit 0 ;;
    *) echo "install.sh: unknown option '$arg'; valid: --dev, --help" >&2; exit 2 ;;
  esac
done
if [ "$dev" = 1 ] && ! command -v chromium >/dev/null 2>&1; then
  # Chromium renders the recorded Meshcat scenes headlessly (tests/test_viz.py only).
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -q
  $SUDO apt-get install -y -q chromium
fi
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install -q -c constraints.txt pip
if [ "$dev" = 1 ]; then extras="dev,fast,mujoco,vision"; what="runtime + test extras"
else extras="fast"; what="runtime"; fi
"$VENV/bin/python" -m pip install -q -c constraints.txt -e ".[$extras]"
# the laws' compiled kernels into the cache now, so that no control loop compiles them
"$VENV/bin/visadapt" warmup
echo "visadapt ($what) installed in $VENV: run $VENV/bin/visadapt, or 'source $VENV/bin/activate' then visadapt"
