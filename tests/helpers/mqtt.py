"""A real mosquitto broker on a free loopback port, for the MQTT tests.

``mosquitto_broker`` (a pytest fixture) starts ``mosquitto -c <conf>`` with
``listener PORT 127.0.0.1``, anonymous access and no persistence, waits for the port and
stops it afterwards. The broker can be killed and restarted on the same port to test
reconnection. The port comes from :func:`tools.ports.free_tcp_port` (below the ephemeral
range, so a client retrying a connect to it can never be handed it as its own source port).

Every MQTT test gets the binary through :func:`require_mosquitto`, the one place that decides
what a missing broker means: under ``CI=true`` the test *fails* (a CI image without mosquitto
would otherwise pass with the MQTT tests silently skipped); elsewhere it is skipped with a
one-line hint. ``scripts/test.sh`` installs mosquitto; the tests start it themselves.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.helpers.net import free_tcp_port, wait_tcp


def find_mosquitto() -> str | None:
    """Path of the mosquitto binary (PATH, then Debian's /usr/sbin), or None."""
    found = shutil.which("mosquitto")
    if found:
        return found
    for p in ("/usr/sbin/mosquitto", "/usr/local/sbin/mosquitto"):
        if os.access(p, os.X_OK):
            return p
    return None


#: The hint printed when the broker is missing (a skip locally, a failure under CI=true).
INSTALL_HINT = "mosquitto is not installed (scripts/test.sh installs it: apt-get install mosquitto)"


def in_ci() -> bool:
    """True when the ``CI`` environment variable says so (``CI=true``, as CI services set it)."""
    return os.environ.get("CI", "").strip().lower() == "true"


def require_mosquitto() -> str:
    """The mosquitto binary for an MQTT test; a missing one fails under CI and skips elsewhere."""
    binary = find_mosquitto()
    if binary is not None:
        return binary
    if in_ci():
        pytest.fail(f"CI=true but {INSTALL_HINT}: the MQTT tests must run in CI, not be skipped",
                    pytrace=False)
    pytest.skip(INSTALL_HINT)


class Mosquitto:
    """One mosquitto child process bound to 127.0.0.1:``port``."""

    def __init__(self, binary: str, port: int, workdir: Path) -> None:
        self.binary = binary
        self.port = port
        self.workdir = workdir
        self.conf = workdir / "mosquitto.conf"
        self.conf.write_text(
            f"listener {port} 127.0.0.1\n"
            "allow_anonymous true\n"
            "persistence false\n"
            "log_dest stdout\n",
            encoding="utf-8",
        )
        os.chmod(workdir, 0o755)  # mosquitto may drop root privileges to user 'mosquitto'
        os.chmod(self.conf, 0o644)
        self.proc: subprocess.Popen[bytes] | None = None
        self.log_path = workdir / "mosquitto.log"

    def start(self, timeout_s: float = 10.0) -> None:
        assert self.proc is None or self.proc.poll() is not None, "already running"
        log = open(self.log_path, "ab")  # noqa: SIM115 - owned by the child
        self.proc = subprocess.Popen([self.binary, "-c", str(self.conf)], stdout=log, stderr=subprocess.STDOUT)
        log.close()
        try:
            wait_tcp(self.port, timeout_s)
        except TimeoutError:
            self.stop()
            raise RuntimeError(
                f"mosquitto did not start: {self.log_path.read_text(errors='replace')[-2000:]}") from None

    def kill(self) -> None:
        """SIGKILL the broker (an abrupt loss, as seen by clients)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"


@pytest.fixture
def mosquitto_broker() -> Iterator[Mosquitto]:
    """A running broker on a free loopback port (fails under CI=true, skips elsewhere, without mosquitto)."""
    binary = require_mosquitto()
    with tempfile.TemporaryDirectory(prefix="cotrack-mqtt-") as d:
        broker = Mosquitto(binary, free_tcp_port(), Path(d))
        broker.start()
        try:
            yield broker
        finally:
            broker.stop()


class Collector:
    """An aiomqtt subscriber that records every message on ``topic`` (JSON-decoded)."""

    def __init__(self, port: int, topic: str = "cotrack/#") -> None:
        import aiomqtt

        self._client = aiomqtt.Client("127.0.0.1", port, identifier=f"test-collector-{os.getpid()}-{id(self)}")
        self.topic = topic
        self.messages: list[tuple[str, object, bool]] = []  # (topic, decoded JSON, retain)
        self._task = None
        self._new = None

    async def __aenter__(self) -> Collector:
        import asyncio

        self._new = asyncio.Event()
        await self._client.__aenter__()
        await self._client.subscribe(self.topic, qos=1)
        self._task = asyncio.create_task(self._loop())
        return self

    async def _loop(self) -> None:
        import json

        async for m in self._client.messages:
            try:
                data = json.loads(m.payload)
            except ValueError:
                data = m.payload
            self.messages.append((str(m.topic), data, bool(m.retain)))
            self._new.set()

    async def __aexit__(self, *exc: object) -> None:
        import asyncio
        import contextlib

        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await self._task
        with contextlib.suppress(Exception):
            await self._client.__aexit__(None, None, None)

    def on(self, topic: str) -> list[object]:
        return [d for t, d, _ in self.messages if t == topic]

    async def wait_for(self, pred, timeout_s: float = 15.0, what: str = "message"):
        """Wait until ``pred(topic, data, retain)`` holds for some message; return that data."""
        import asyncio

        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        seen = 0
        while True:
            for t, d, r in self.messages[seen:]:
                if pred(t, d, r):
                    return d
            seen = len(self.messages)
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise AssertionError(f"no {what} within {timeout_s} s; got {self.messages[-10:]}")
            self._new.clear()
            try:
                await asyncio.wait_for(self._new.wait(), remaining)
            except TimeoutError:
                pass

    async def publish(self, topic: str, payload: bytes | str, retain: bool = False) -> None:
        await self._client.publish(topic, payload, qos=1, retain=retain)
