#!/usr/bin/env bash
set -euo pipefail
cd "$(dirname "$0")/.."
source tools/setup.sh
echo "demo: not built yet" >&2
exit 2
