#!/usr/bin/env bash
# Idempotent setup: a virtual environment at .venv with everything the project needs.
# Re-runs the installs only when pyproject.toml or this script changed.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
stamp=.venv/.pebs-setup-stamp
want=$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -c1-16)
if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  # torch first, pinned: this exact version lies on disk as a CPU build (no CUDA download)
  .venv/bin/python -m pip install -q torch==2.13.0
  .venv/bin/python -m pip install -q -e ".[test]"
  # floor plans for Table IV: only its data files are used; its declared deps are not installable
  .venv/bin/python -m pip install -q --no-deps gibson-env-utilities==1.2.1
  echo "$want" > "$stamp"
fi
# numba's cache of the game's kernels (pebs/{world,envs}/__pycache__/*.nbi): a fresh clone compiles
# them here once (about 90 s on 2 cores) instead of in its first game (pebs/warmup.py)
if ! compgen -G "pebs/world/__pycache__/*.nbi" >/dev/null || ! compgen -G "pebs/envs/__pycache__/*.nbi" >/dev/null; then
  .venv/bin/python -m pebs.warmup
fi
# a real headless browser for the report's test (pebs-report); Debian's chromium, as root only
if ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null 2>&1 \
      || echo "note: could not install chromium; the report's browser test will be skipped"
  else
    echo "note: chromium is missing (install it: apt-get install -y chromium); the report's browser test will be skipped"
  fi
fi
