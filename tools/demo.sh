#!/usr/bin/env bash
# Set everything up on a fresh machine and run the demo (`mavswarm demo`): start the SITL stub
# as its own process (4 drones, ArduCopter-like and PX4-like, 25 PoI, obstacles, GPS noise
# 1.5 m), assign the PoI, upload each drone's mission and fly them with one onboard loop per
# vehicle (Kalman-filtered pose, adaptive-delta potential field, safety filter, local bus);
# print the summary and write summary.json and flight.png to out/demo/. Extra arguments go to
# `mavswarm demo` (`--auto` flies the older precomputed AUTO missions instead, for comparison).
set -euo pipefail
cd "$(dirname "$0")/.."
source tools/setup.sh
exec python -m mavswarm demo "$@"
