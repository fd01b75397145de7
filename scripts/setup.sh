#!/usr/bin/env bash
# One-time set-up on a fresh machine: system packages (root only, when missing), a virtual
# environment in .venv, torch (the local CPU wheel), then this package with its test and Ray extras.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null || PY=python3

bash scripts/setup_system.sh

stamp="$VENV/.installed-$(sha256sum pyproject.toml | cut -c1-16)"
if [ -f "$stamp" ]; then
  echo "[setup] $VENV up to date"
  exit 0
fi
[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
"$VENV/bin/pip" install -q --upgrade pip
# torch first, pinned: an unpinned torch pulls a multi-GB CUDA build here.
"$VENV/bin/pip" install -q "torch==2.13.0"
"$VENV/bin/pip" install -q -e ".[dev,ray]"
"$VENV/bin/pip" check
rm -f "$VENV"/.installed-*
touch "$stamp"
echo "[setup] ready: $VENV"
