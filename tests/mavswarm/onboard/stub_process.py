"""The SITL stub as a separate process for the onboard tests (``python -m sim``), on free
loopback ports, and a small world to fly.

The loop under test reaches the stub only over UDP, as it would reach a real autopilot.
Vehicle ``i`` (0-based) sends to ``gcs_port`` and binds ``local_base + i``: a second ground
station (a "pilot") reaches it with ``udpout:127.0.0.1:{local_base + i}``.
"""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavswarm.onboard.demo import StubLog
from tests.sim.sim_helpers import contiguous_udp_block, free_udp_ports


def small_world(
    autopilots: Sequence[str] = ("ardupilot", "px4"), *, pois: int = 4, **params: float
) -> dict[str, Any]:
    """A 24 m x 24 m world with one box in the middle, vehicles 6 m apart on the south edge
    and ``pois`` PoI on the far side."""
    spots = [(18.0, 4.0), (18.0, 18.0), (10.0, 20.0), (10.0, 3.0), (20.0, 11.0), (4.0, 20.0)][:pois]
    return {
        "name": "onboard-test",
        "dims": 2,
        "area": {"min": [0.0, 0.0], "max": [24.0, 24.0]},
        "obstacles": [{"type": "box", "min": [10.0, 10.0], "max": [12.0, 12.0]}],
        "vehicles": [
            {"system_id": i + 1, "spawn": [1.0, 6.0 + 6.0 * i], "autopilot": ap}
            for i, ap in enumerate(autopilots)
        ],
        "pois": [{"position": list(p)} for p in spots],
        "params": {
            "cruise_alt_m": 8.0,
            "collision_radius_m": 0.4,
            "gamma_m": 1.0,
            "range_max_m": 10.0,
            "LAND_SPEED": 150.0,
            "MPC_LAND_SPEED": 1.2,
            **params,
        },
    }


@dataclass
class Stub:
    proc: subprocess.Popen[str]
    scenario_path: Path
    gcs_port: int
    local_base: int
    log_path: Path
    api_base: int | None = None
    output: str = ""

    @property
    def gcs_url(self) -> str:
        return f"udpin:127.0.0.1:{self.gcs_port}"

    def api_url(self, index: int) -> str:
        """Vehicle ``index``'s own link (``--api-port-base``): one loop process each."""
        assert self.api_base is not None, "start the stub with api=True"
        return f"udpin:127.0.0.1:{self.api_base + index}"

    def pilot_url(self, index: int) -> str:
        return f"udpout:127.0.0.1:{self.local_base + index}"

    def stop(self) -> StubLog:
        """Stop the stub (SIGINT: it writes its log) and read the log back."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.output = self.proc.communicate(timeout=30)[0]
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.output = self.proc.communicate()[0]
        return StubLog.read(self.log_path)


@contextlib.contextmanager
def stub_process(
    tmp_path: Path,
    doc: dict[str, Any],
    *,
    speedup: float = 4.0,
    gps_noise_m: float = 0.0,
    extra: Sequence[str] = (),
    api: bool = False,
) -> Iterator[Stub]:
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(doc))
    n = len(doc["vehicles"])
    (gcs,) = free_udp_ports(1)
    base = contiguous_udp_block(n)
    log_path = tmp_path / "flight.npz"
    api_base = contiguous_udp_block(n) if api else None
    cmd = [
        sys.executable,
        "-m",
        "sim",
        "--scenario",
        str(path),
        "--speedup",
        str(speedup),
        "--gcs-port",
        str(gcs),
        "--api-port-base",
        str(api_base or 0),
        "--local-port-base",
        str(base),
        "--log",
        str(log_path),
        "--seed",
        "1",
        "--gps-noise-m",
        str(gps_noise_m),
        *extra,
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    stub = Stub(proc, path, gcs, base, log_path, api_base)
    try:
        yield stub
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                stub.output = proc.communicate(timeout=30)[0]
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
