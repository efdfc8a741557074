"""The stub as its own process (``python -m sim``) on free loopback ports, with its stdout and
stderr captured, for the tests that must see what a user would see (a traceback, the summary,
the exit status) and that must survive what they send."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from tests.sim.sim_helpers import contiguous_udp_block, free_udp_ports

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class StubProcess:
    proc: subprocess.Popen[str]
    local_base: int  # vehicle i binds local_base + i
    gcs_port: int
    api_base: int | None
    stdout: str = ""
    stderr: str = ""
    returncode: int | None = None
    summary: dict[str, Any] = field(default_factory=dict)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 15.0) -> None:
        """SIGINT (a clean stop: summary and exit 0), then collect the output."""
        if self.returncode is not None:
            return
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            out, err = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        self.stdout, self.stderr = out, err
        self.returncode = self.proc.returncode
        for line in out.splitlines():
            if line.startswith("mavswarm-sim summary: "):
                self.summary = json.loads(line.split(": ", 1)[1])

    @property
    def output(self) -> str:
        return self.stdout + self.stderr

    def client(self, system_id: int = 1, source_system: int = 255) -> Any:
        """A pymavlink ``udpout`` link to vehicle ``system_id``'s own port (it answers it after
        the first HEARTBEAT)."""
        m = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{self.local_base + system_id - 1}",
            source_system=source_system,
            source_component=190,
            dialect="ardupilotmega",
        )
        return m


def wait_heartbeat(m: Any, timeout_s: float = 15.0) -> Any:
    """Send HEARTBEATs (a ground station's) until the vehicle's HEARTBEAT comes back."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m.mav.heartbeat_send(
            mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
        )
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.get_srcComponent() == 1:
            return hb
    raise AssertionError("no HEARTBEAT from the stub")


@contextlib.contextmanager
def stub_process(
    *args: str, vehicles: int = 1, api: bool = False, speedup: float = 5.0
) -> Iterator[StubProcess]:
    """Run ``python -m sim`` with ``args`` on free ports; stops it (SIGINT) on exit."""
    local_base = contiguous_udp_block(vehicles)
    gcs = free_udp_ports(1)[0]
    api_base = contiguous_udp_block(vehicles) if api else None
    cmd = [
        sys.executable,
        "-m",
        "sim",
        "--vehicles",
        str(vehicles),
        "--speedup",
        f"{speedup:g}",
        "--local-port-base",
        str(local_base),
        "--gcs-port",
        str(gcs),
        "--api-port-base",
        str(api_base or 0),
        *args,
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    stub = StubProcess(proc, local_base, gcs, api_base)
    try:
        yield stub
    finally:
        stub.stop()
