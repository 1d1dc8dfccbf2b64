"""tools.ports: free loopback port blocks below the ephemeral range, never handed out twice."""

from __future__ import annotations

import socket

from tools.ports import PORT_RANGE, free_tcp_port, free_udp_block


def test_a_block_binds_and_stays_below_the_ephemeral_range() -> None:
    base = free_udp_block(3)
    assert PORT_RANGE[0] <= base and base + 20 < PORT_RANGE[1]
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
    try:
        for i, s in enumerate(socks):
            s.bind(("127.0.0.1", base + 10 * i))
    finally:
        for s in socks:
            s.close()


def test_two_requests_in_a_row_never_overlap() -> None:
    a, b = free_udp_block(3), free_udp_block(3)
    assert not {a, a + 10, a + 20} & {b, b + 10, b + 20}
    assert free_tcp_port() != free_tcp_port()


def test_a_block_from_a_requested_base_skips_a_taken_port() -> None:
    first = free_udp_block(1)
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", first + 300))
    try:
        base = free_udp_block(2, first=first + 300)
        assert base >= first + 400 and (base - first) % 100 == 0
    finally:
        taken.close()


def test_a_long_lived_process_does_not_run_out_of_blocks() -> None:
    """A pytest session asks for hundreds of blocks: each is new, none overlaps another."""
    from tools import ports

    seen: set[int] = set()
    for _ in range(300):
        base = ports.free_udp_block(3)
        block = {base, base + 10, base + 20}
        assert not seen & block
        seen |= block
    for _ in range(50):
        p = ports.free_tcp_port()
        assert p not in seen
        seen.add(p)
