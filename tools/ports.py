"""Free loopback ports for the processes the tools and the tests start (127.0.0.1 only).

One home for picking ports. Blocks are chosen below the kernel's ephemeral range (32768-60999
on Linux): a port there can be taken at any moment by some client's outgoing socket, and a TCP
client that connects to a closed port in that range can even connect to itself (the kernel
may pick the destination as its own source port; docs/results/design-notes.md, "Tools"). The
scan starts at a point derived from the process id, so concurrent runs (pytest
workers, parallel campaigns) start apart; a block is taken when every port of it binds and none
of it was handed out before by this process (two blocks asked for in a row, before either is
bound, never overlap).
"""

from __future__ import annotations

import math
import os
import socket

__all__ = ["PORT_RANGE", "free_tcp_port", "free_udp_block"]

#: Where blocks are looked for: [start, stop), below the ephemeral range.
PORT_RANGE = (20000, 32000)

_handed_out: set[int] = set()


def _binds(kind: int, ports: list[int]) -> bool:
    socks: list[socket.socket] = []
    try:
        for p in ports:
            s = socket.socket(socket.AF_INET, kind)
            socks.append(s)
            s.bind(("127.0.0.1", p))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


def _scan(kind: int, count: int, spacing: int, first: int | None, step: int) -> int:
    lo, hi = PORT_RANGE
    top = hi - spacing * (count - 1)
    if first is not None:  # from a requested base upwards (the demo's 14560, 14570, ...)
        candidates = list(range(first, min(first + 2000, 65536 - spacing * (count - 1)), step))
    else:
        span = top - lo
        start = (os.getpid() * 7919) % span
        # Every base of the range, visited in strides of ``step`` (coprime with the span, so the
        # walk reaches each base once): blocks handed out in a row land apart, and a long-lived
        # process (a whole pytest session) does not run out after span / step blocks.
        stride = step if math.gcd(step, span) == 1 else 1
        candidates = [lo + (start + k * stride) % span for k in range(span)]
    for base in candidates:
        ports = [base + spacing * i for i in range(count)]
        if not _handed_out.intersection(ports) and _binds(kind, ports):
            _handed_out.update(ports)
            return base
    where = f"from {first}" if first is not None else f"in {lo}..{hi}"
    raise RuntimeError(f"no block of {count} free port(s) {spacing} apart {where}")


def free_udp_block(count: int = 1, spacing: int = 10, *, first: int | None = None) -> int:
    """A base port B with B + spacing * i free on UDP for i < count.

    Args:
        count: ports in the block.
        spacing: distance between them (10: cotrack's vehicle i listens on base + 10 i).
        first: scan upwards from this port in steps of 100 (None: anywhere in :data:`PORT_RANGE`).
    """
    return _scan(socket.SOCK_DGRAM, count, spacing, first, 100 if first is not None else 997)


def free_tcp_port() -> int:
    """A free TCP port in :data:`PORT_RANGE` (for a server a test starts: a broker, a fake SITL)."""
    return _scan(socket.SOCK_STREAM, 1, 1, None, 997)
