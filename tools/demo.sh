#!/usr/bin/env bash
# Set everything up on a fresh machine and run the demo: assign the PoI of missions/paper-2d.json
# to its two drones, plan collision-free paths, fly them on the SITL stub over MAVLink, and
# write summary.json, plan.png and flight.png to out/demo/. Extra arguments go to tools/demo.py.
set -euo pipefail
cd "$(dirname "$0")/.."
source tools/setup.sh
exec python tools/demo.py "$@"
