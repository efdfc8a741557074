#!/usr/bin/env bash
# Set everything up on a fresh machine and run the whole test suite: ruff (lint and format),
# mypy, pytest.
# Usage: tools/test.sh [extra pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."
source tools/setup.sh
echo "== ruff"; ruff check .; ruff format --check .
echo "== mypy"; mypy
echo "== pytest"; python -m pytest "$@"
