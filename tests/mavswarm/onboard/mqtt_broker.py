"""A real Mosquitto broker for the bus tests, started on a free loopback port.

Use the fixture: ``from tests.mavswarm.onboard.mqtt_broker import mqtt_broker`` in a test
module (pytest then finds it), and take ``mqtt_broker: Broker`` as an argument; ``broker.url``
is the bus URL. Without a ``mosquitto`` binary the fixture fails with a message saying how to
install it (``tools/setup.sh`` does), never skips.
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from mavswarm.ports import free_tcp_port

SEARCH = ("/usr/sbin/mosquitto", "/usr/local/sbin/mosquitto", "/opt/homebrew/sbin/mosquitto")


def mosquitto_binary() -> str:
    found = shutil.which("mosquitto") or next((p for p in SEARCH if Path(p).is_file()), None)
    if found is None:
        pytest.fail(
            "no mosquitto binary on PATH or in /usr/sbin: install the Debian package "
            "'mosquitto' (tools/setup.sh installs it when run as root)",
            pytrace=False,
        )
    return found


@dataclass
class Broker:
    workdir: Path
    port: int = field(default_factory=free_tcp_port)
    proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"

    def start(self, timeout_s: float = 10.0) -> None:
        conf = self.workdir / "mosquitto.conf"
        conf.write_text(
            f"listener {self.port} 127.0.0.1\nallow_anonymous true\npersistence false\n"
        )
        log = (self.workdir / "mosquitto.log").open("ab")
        self.proc = subprocess.Popen(
            [mosquitto_binary(), "-c", str(conf)], stdout=log, stderr=subprocess.STDOUT
        )
        deadline = time.monotonic() + timeout_s
        while True:
            if self.proc.poll() is not None:
                text = (self.workdir / "mosquitto.log").read_text(errors="replace")
                pytest.fail(f"mosquitto exited with {self.proc.returncode}: {text[-2000:]}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    return
            except OSError:
                if time.monotonic() > deadline:
                    pytest.fail(f"mosquitto did not listen on port {self.port}")
                time.sleep(0.05)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None

    def restart(self) -> None:
        self.stop()
        self.start()


@pytest.fixture
def mqtt_broker(tmp_path: Path) -> Iterator[Broker]:
    b = Broker(tmp_path)
    b.start()
    try:
        yield b
    finally:
        b.stop()
