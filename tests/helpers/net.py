"""Loopback networking helpers for tests (never any address outside 127.0.0.0/8)."""

from __future__ import annotations

import socket
import time


def free_udp_port_block(count: int = 1, spacing: int = 10, start: int = 20000, stop: int = 60000) -> int:
    """Return a base port such that base + spacing*i (i < count) are all free UDP ports."""
    import random

    rnd = random.Random()  # port choice only; not part of any simulated result
    for _ in range(500):
        base = rnd.randrange(start, stop - spacing * count)
        socks = []
        try:
            for i in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("127.0.0.1", base + spacing * i))
                socks.append(s)
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free UDP port block found")


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_tcp(port: int, timeout_s: float = 10.0) -> None:
    """Block until something accepts TCP connections on 127.0.0.1:port."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise TimeoutError(f"nothing listening on 127.0.0.1:{port} after {timeout_s} s")
