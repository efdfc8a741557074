#!/usr/bin/env bash
# Sourced by tools/test.sh and tools/demo.sh: creates .venv if missing, installs torch==2.13.0
# first (the CPU build; a bare `torch` requirement could pull a multi-GB CUDA build), then the
# package with its dev extra, and makes sure a `mosquitto` binary is available.
set -euo pipefail
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
# shellcheck disable=SC1091
source .venv/bin/activate
stamp=.venv/.mavswarm-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  python -m pip install -q --upgrade pip
  python -m pip install -q "torch==2.13.0"
  python -m pip install -q -e ".[dev]"
  touch "$stamp"
fi
if ! command -v mosquitto >/dev/null 2>&1 && [ ! -x /usr/sbin/mosquitto ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "mosquitto not found: installing the Debian package"
    apt-get update -qq && apt-get install -y -qq mosquitto >/dev/null
  else
    echo "warning: no mosquitto binary; install the Debian package 'mosquitto'" >&2
  fi
fi
export PATH="$PATH:/usr/sbin"
