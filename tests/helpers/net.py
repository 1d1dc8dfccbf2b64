"""Loopback networking helpers for tests (never any address outside 127.0.0.0/8)."""

from __future__ import annotations

import socket
import time

from tools.ports import free_tcp_port, free_udp_block

__all__ = ["free_tcp_port", "free_udp_block", "wait_tcp"]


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
